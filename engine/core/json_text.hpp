#pragma once
// JSON text for a file. File names on Linux are bytes, not necessarily UTF-8, and
// nlohmann::json refuses to serialise invalid UTF-8 (type_error 316) – which would lose a
// whole run's results at the final write. Invalid bytes become U+FFFD instead.
#include <string>

namespace splatpose {

template <class Json>
std::string json_text(const Json& j, int indent = 2) {
  return j.dump(indent, ' ', false, Json::error_handler_t::replace) + "\n";
}

}  // namespace splatpose
