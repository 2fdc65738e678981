// consumer [--refine MODE] MODEL [IMAGE...]: one results.json entry per image, through
// splatpose::Inspector.
#include <splatpose/inspector.hpp>

#include <iostream>
#include <string>

int main(int argc, char** argv) {
  splatpose::InspectorOptions options;
  int first = 1;
  if (argc > 2 && std::string(argv[1]) == "--refine") {
    options.refine = argv[2];
    first = 3;
  }
  if (argc <= first) {
    std::cerr << "usage: consumer [--refine MODE] MODEL [IMAGE...]\n";
    return 2;
  }
  try {
    splatpose::Inspector inspector(argv[first], options);
    std::cout << "splatpose " << splatpose::Inspector::version() << "\n";
    for (int i = first + 1; i < argc; ++i) std::cout << inspector.detect(argv[i]).json << "\n";
  } catch (const std::exception& e) {
    std::cout << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
