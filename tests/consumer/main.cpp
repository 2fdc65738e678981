// consumer MODEL [IMAGE...]: one results.json entry per image, through splatpose::Inspector.
#include <splatpose/inspector.hpp>

#include <iostream>

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: consumer MODEL [IMAGE...]\n";
    return 2;
  }
  try {
    splatpose::Inspector inspector(argv[1]);
    std::cout << "splatpose " << splatpose::Inspector::version() << "\n";
    for (int i = 2; i < argc; ++i) std::cout << inspector.detect(argv[i]).json << "\n";
  } catch (const std::exception& e) {
    std::cout << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
