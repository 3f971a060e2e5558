// A lean interrupt-driven USART0 driver for the ATmega328P (AVR only; the host tests do not use
// it). Replaces the Arduino core's HardwareSerial, whose per-byte write() and TX interrupt cost
// about 14 us a byte (profiled in simavr: 30 % of the CPU at 1 kHz sampling), with a 256-byte TX
// ring whose indices wrap by themselves and a TX interrupt of a few instructions.
#ifndef BATWING_FW_BW_UART_AVR_H
#define BATWING_FW_BW_UART_AVR_H

#include <avr/interrupt.h>
#include <avr/io.h>
#include <stddef.h>
#include <stdint.h>
#include <util/atomic.h>

namespace bw_uart {

extern volatile uint8_t tx_head;
extern volatile uint8_t tx_tail;
extern uint8_t tx_buf[256];
extern volatile uint8_t rx_head;
extern volatile uint8_t rx_tail;
extern uint8_t rx_buf[64];
extern volatile uint16_t rx_dropped;  // bytes lost: RX ring full, or USART overrun/frame error

// 8N1 at baud with U2X (500 000 and 1 000 000 are exact at 16 MHz).
inline void init(uint32_t baud) {
  const uint16_t ubrr = static_cast<uint16_t>((F_CPU / 4UL / baud - 1UL) / 2UL);
  UBRR0H = static_cast<uint8_t>(ubrr >> 8);
  UBRR0L = static_cast<uint8_t>(ubrr);
  UCSR0A = _BV(U2X0);
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

// Free bytes in the TX ring.
inline uint8_t tx_free() { return static_cast<uint8_t>(tx_tail - tx_head - 1); }

// Queues n bytes if they all fit; false (nothing queued) otherwise. Never blocks.
inline bool try_write(const uint8_t* p, size_t n) {
  if (n > tx_free()) return false;
  uint8_t h = tx_head;
  for (size_t i = 0; i < n; ++i) tx_buf[h++] = p[i];
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    tx_head = h;
    UCSR0B |= _BV(UDRIE0);
  }
  return true;
}

// Queues n bytes (n < 256), waiting for room while the TX interrupt drains the ring.
inline void write(const uint8_t* p, size_t n) {
  while (!try_write(p, n)) {
  }
}

// Next received byte; false if none. Reading UCSR0A here also tells simavr's USART model
// that the receiver is idle (it flow-controls its pty on these reads); on hardware it is one
// harmless register read.
inline bool read(uint8_t* b) {
  (void)UCSR0A;
  if (rx_tail == rx_head) return false;
  *b = rx_buf[rx_tail];
  rx_tail = static_cast<uint8_t>((rx_tail + 1) & (sizeof rx_buf - 1));
  return true;
}

}  // namespace bw_uart

#endif  // BATWING_FW_BW_UART_AVR_H
