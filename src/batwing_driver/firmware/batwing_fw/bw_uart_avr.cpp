// USART0 interrupt handlers and buffers of bw_uart_avr.h (compiled for the AVR only).
#if defined(__AVR__)
#include "bw_uart_avr.h"

namespace bw_uart {

volatile uint8_t tx_head = 0;
volatile uint8_t tx_tail = 0;
uint8_t tx_buf[256];
volatile uint8_t rx_head = 0;
volatile uint8_t rx_tail = 0;
uint8_t rx_buf[64];
volatile uint16_t rx_dropped = 0;

}  // namespace bw_uart

ISR(USART_UDRE_vect) {
  using namespace bw_uart;
  const uint8_t t = tx_tail;
  if (t == tx_head) {
    UCSR0B &= static_cast<uint8_t>(~_BV(UDRIE0));  // ring empty: stop the interrupt
    return;
  }
  UDR0 = tx_buf[t];
  tx_tail = static_cast<uint8_t>(t + 1);
}

ISR(USART_RX_vect) {
  using namespace bw_uart;
  const uint8_t status = UCSR0A;
  const uint8_t b = UDR0;
  if (status & (_BV(FE0) | _BV(DOR0))) ++rx_dropped;
  const uint8_t next = static_cast<uint8_t>((rx_head + 1) & (sizeof rx_buf - 1));
  if (next == rx_tail) {
    ++rx_dropped;
    return;
  }
  rx_buf[rx_head] = b;
  rx_head = next;
}
#endif  // __AVR__
