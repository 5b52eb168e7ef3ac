/**
 * @file fuzz_input.h
 * @brief Reads typed values off a libFuzzer input, front to back; past the end every read gives zeros, so any input
 * (empty included) is a valid one.
 */
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

/// A property of the code under test; when it does not hold, says which and aborts (libFuzzer saves the input).
#define FUZZ_CHECK(condition)                                                                 \
  do                                                                                          \
  {                                                                                           \
    if (!(condition))                                                                         \
    {                                                                                         \
      std::fprintf(stderr, "%s:%d: property violated: %s\n", __FILE__, __LINE__, #condition); \
      std::abort();                                                                           \
    }                                                                                         \
  } while (false)

namespace tagloc_fuzz
{
class FuzzInput
{
public:
  FuzzInput(const uint8_t* data, std::size_t size) : data_(data), size_(size) {}

  uint8_t u8()
  {
    return pos_ < size_ ? data_[pos_++] : 0;
  }
  uint16_t u16()
  {
    const uint16_t lo = u8();
    return static_cast<uint16_t>(lo | (u8() << 8));
  }
  /// A value in [lo, hi] on a 16-bit grid.
  double range(double lo, double hi)
  {
    return lo + (hi - lo) * (u16() / 65535.0);
  }
  /// Any double, NaN, infinities and denormals included (8 raw bytes).
  double rawDouble()
  {
    uint8_t b[8];
    for (uint8_t& x : b)
    {
      x = u8();
    }
    double d;
    std::memcpy(&d, b, sizeof d);
    return d;
  }
  /// Skips to byte `offset` (a fixed header layout: later fields do not move when earlier ones change).
  void seek(std::size_t offset)
  {
    pos_ = offset;
  }
  const uint8_t* rest() const
  {
    return pos_ < size_ ? data_ + pos_ : nullptr;
  }
  std::size_t restSize() const
  {
    return pos_ < size_ ? size_ - pos_ : 0;
  }

private:
  const uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};
}  // namespace tagloc_fuzz
