// CRC-16/CCITT-FALSE: polynomial 0x1021, init 0xFFFF, no reflection, no final xor.
// crc16("123456789") == 0x29B1. Byte-wise, no table.
// No Arduino.h: compiled on the host by firmware/host_test and by the firmware.
#ifndef BATWING_FW_BW_CRC16_H
#define BATWING_FW_BW_CRC16_H

#include <stddef.h>
#include <stdint.h>

#if defined(__AVR__)
#include <util/crc16.h>
#endif

namespace bw {

const uint16_t kCrcInit = 0xFFFF;

#if defined(__AVR__)
// avr-libc's hand-written assembly of the same polynomial (XMODEM update = CCITT-FALSE with
// init 0xFFFF), about 25 cycles a byte; the portable form below compiles to shift loops on the
// AVR (avr-gcc has no barrel shifter) and cost several times that. The firmware-in-the-loop
// test checks this path against the Python codec.
inline uint16_t crc16_update(uint16_t crc, uint8_t byte) { return _crc_xmodem_update(crc, byte); }
#else
inline uint16_t crc16_update(uint16_t crc, uint8_t byte) {
  crc = static_cast<uint16_t>((crc >> 8) | (crc << 8));
  crc ^= byte;
  crc ^= static_cast<uint16_t>((crc & 0xFF) >> 4);
  crc ^= static_cast<uint16_t>(crc << 12);
  crc ^= static_cast<uint16_t>((crc & 0xFF) << 5);
  return crc;
}
#endif

uint16_t crc16(const uint8_t* data, size_t len, uint16_t crc = kCrcInit);

}  // namespace bw

#endif  // BATWING_FW_BW_CRC16_H
