#include "bw_cobs.h"

namespace bw {

size_t cobs_encode(const uint8_t* src, size_t n, uint8_t* dst, size_t cap) {
  if (cap < cobs_max_encoded(n)) return 0;
  size_t code_at = 0;  // where the current block's code byte goes
  size_t out = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; ++i) {
    if (src[i] == 0) {
      dst[code_at] = code;
      code_at = out++;
      code = 1;
    } else {
      dst[out++] = src[i];
      if (++code == 0xFF) {  // a full block of 254 data bytes
        dst[code_at] = code;
        if (i + 1 == n) return out;  // ends the data: no trailing 0x01 block
        code_at = out++;
        code = 1;
      }
    }
  }
  dst[code_at] = code;
  return out;
}

long cobs_decode(const uint8_t* src, size_t n, uint8_t* dst, size_t cap) {
  size_t i = 0;
  size_t out = 0;
  while (i < n) {
    const uint8_t code = src[i];
    if (code == 0) return -1;
    const size_t end = i + code;
    if (end > n) return -1;
    ++i;
    while (i < end) {
      if (out >= cap) return -1;
      dst[out++] = src[i++];
    }
    if (code != 0xFF && i < n) {
      if (out >= cap) return -1;
      dst[out++] = 0;
    }
  }
  return static_cast<long>(out);
}

}  // namespace bw
