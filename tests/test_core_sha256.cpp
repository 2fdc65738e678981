// SHA-256 against the FIPS 180-4 example vectors, across block boundaries and for files;
// hash64 by its properties.
#include <gtest/gtest.h>

#include <fstream>
#include <set>

#include "engine/core/error.hpp"
#include "engine/core/hash64.hpp"
#include "engine/core/sha256.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;

TEST(Sha256, FipsExampleVectors) {
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  // 56 bytes: the length no longer fits in the first block.
  EXPECT_EQ(sha256_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(sha256_hex(std::string(1000000, 'a')), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(Sha256, FileDigestIsTheContentsDigestAndAMissingFileIsNamed) {
  const auto dir = testkit::temp_dir("sha256");
  // Longer than the 1 MiB read chunk, and not a multiple of 64 bytes.
  std::string bytes(3 * (1 << 20) + 17, '\0');
  for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = char((i * 131) ^ (i >> 9));
  { std::ofstream(dir / "f.bin", std::ios::binary) << bytes; }
  EXPECT_EQ(sha256_file_hex(dir / "f.bin"), sha256_hex(bytes));
  EXPECT_NE(sha256_hex(bytes), sha256_hex(bytes.substr(1)));
  try {
    sha256_file_hex(dir / "missing.bin");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("missing.bin"), std::string::npos) << e.what();
  }
}

// hash64, the caches' fingerprint and checksum: a flip of any bit, or a zero byte more or
// less, changes it; the empty input (a null view too) hashes without reading anything.
TEST(Hash64, EveryBitAndTheLengthCount) {
  const std::string base = "seventeen bytes!!";
  const std::uint64_t h = hash64(base);
  EXPECT_EQ(hash64(base), h);
  std::set<std::uint64_t> seen{h};
  for (std::size_t i = 0; i < base.size(); ++i)
    for (int b = 0; b < 8; ++b) {
      std::string s = base;
      s[i] = char(s[i] ^ (1 << b));
      EXPECT_TRUE(seen.insert(hash64(s)).second) << "byte " << i << " bit " << b;
    }
  for (std::size_t n = 0; n <= 17; ++n) EXPECT_TRUE(seen.insert(hash64(std::string(n, '\0'))).second) << n << " zeros";
  EXPECT_EQ(hash64(std::string_view()), hash64(""));
  EXPECT_NE(hash64("b", hash64("a")), hash64("a", hash64("b")));
}
