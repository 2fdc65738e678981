#pragma once
// How visible a defect is: the colour difference between the defective image and its
// clean twin (the same pose without the defect) over the defect's mask, in CIEDE2000,
// the CIE's perceptual colour difference (about 1 at a just-noticeable difference).
#include "engine/dataset/colour.hpp"
#include "engine/dataset/image.hpp"

namespace splatpose::synth {

// CIEDE2000 with kL = kC = kH = 1 (Sharma, Wu and Dalal 2005).
double ciede2000(const Lab& x, const Lab& y);

// Mean CIEDE2000 between `image` and `clean` over the pixels where `mask` (1 channel) is
// > 0; 0 for an empty mask. All three the same size, RGB for the images.
double mean_ciede2000(const Image& image, const Image& clean, const Image& mask);

}  // namespace splatpose::synth
