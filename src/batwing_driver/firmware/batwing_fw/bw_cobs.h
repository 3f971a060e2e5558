// Consistent Overhead Byte Stuffing (Cheshire & Baker 1999): the encoded data has no 0x00, so a
// single 0x00 can delimit frames. No Arduino.h: compiled on the host and for the AVR.
#ifndef BATWING_FW_BW_COBS_H
#define BATWING_FW_BW_COBS_H

#include <stddef.h>
#include <stdint.h>

namespace bw {

// Worst-case encoded size of n bytes (without the delimiter).
inline size_t cobs_max_encoded(size_t n) { return n + n / 254 + 1; }

// Encodes src[0..n) into dst (capacity cap, no delimiter appended). Returns the encoded length,
// or 0 if dst is too small. src and dst must not overlap.
size_t cobs_encode(const uint8_t* src, size_t n, uint8_t* dst, size_t cap);

// Decodes src[0..n) (no delimiter inside) into dst (capacity cap; dst may equal src: decoding
// in place is safe). Returns the decoded length, or -1 if a code byte is 0x00 or runs past the
// end, or the output would exceed cap.
long cobs_decode(const uint8_t* src, size_t n, uint8_t* dst, size_t cap);

}  // namespace bw

#endif  // BATWING_FW_BW_COBS_H
