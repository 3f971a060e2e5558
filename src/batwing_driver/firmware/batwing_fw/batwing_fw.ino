// batwing rig firmware for the Arduino Uno (ATmega328P, 16 MHz).
//
// Thin hardware layer over the host-tested logic (bw_controller.*) and codec (bw_protocol.*):
// Timer1 starts the ADC at the sample rate (A0 then A1, one SAMPLE frame per pair), Timer2
// drives both motors' PWM through an L298N, INT0 timestamps the crank hall sensor, and the
// main loop moves bytes between the UART and the controller. Pins, parts and calibration:
// firmware/README.md. Protocol: src/batwing_driver/PROTOCOL.md.
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "bw_config.h"
#include "bw_controller.h"
#include "bw_protocol.h"
#include "bw_uart_avr.h"

namespace {

// ---- pins (README.md) ----
const uint8_t kPinPwmUp = 3;     // OC2B -> L298N ENA, upstroke motor
const uint8_t kPinPwmDown = 11;  // OC2A -> L298N ENB, downstroke motor
const uint8_t kPinIn1 = 4;       // L298N IN1/IN2: upstroke motor direction
const uint8_t kPinIn2 = 5;
const uint8_t kPinIn3 = 7;       // L298N IN3/IN4: downstroke motor direction
const uint8_t kPinIn4 = 8;
const uint8_t kPinHall = 2;      // INT0, crank hall sensor (open collector, active low)
const uint8_t kPinLed = 13;      // on while the motors are enabled
const uint8_t kAdcUp = 0;        // A0: upstroke motor current (ACS712-5A in its lead)
const uint8_t kAdcDown = 1;      // A1: downstroke motor current (ACS712-5A in its lead)

const uint32_t kBaud = BW_BAUD;       // bw_config.h (BW_BAUD_DEFAULT unless a variant)
const uint32_t kTickUs = bw::kTickUs;
const uint32_t kStatusUs = bw::kStatusPeriodUs;

// ---- sample ring, filled by the ADC interrupt ----
struct RawSample {
  uint32_t seq;
  uint32_t t_us;
  uint16_t up;
  uint16_t down;
  int16_t duty;
};
const uint8_t kRingSize = 8;  // power of two
RawSample g_ring[kRingSize];
volatile uint8_t g_head = 0;
volatile uint8_t g_tail = 0;
volatile uint32_t g_seq = 0;
volatile bool g_overrun = false;
volatile int16_t g_duty_permille = 0;
volatile uint8_t g_adc_channel = 0;
volatile uint16_t g_adc_first = 0;
volatile uint32_t g_adc_time = 0;

volatile uint32_t g_hall_time = 0;
volatile uint8_t g_hall_count = 0;

bw::Controller g_ctl;
bw::CrankTracker g_crank;
bw::StreamDecoder g_rx(bw::kAcceptCommands);
uint8_t g_hall_seen = 0;
uint32_t g_last_tick = 0;
uint32_t g_last_status = 0;

void on_hall() {
  g_hall_time = micros();
  ++g_hall_count;
}

void configure_sample_timer(uint16_t rate_hz) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    TCCR1B = 0;
    TCCR1A = 0;
    TCNT1 = 0;
    uint32_t ticks = 2000000UL / rate_hz;  // clk/8 = 2 MHz
    uint8_t cs = _BV(CS11);
    if (ticks > 65536UL) {
      ticks = 250000UL / rate_hz;          // clk/64 = 250 kHz for slow rates
      cs = _BV(CS11) | _BV(CS10);
    }
    OCR1A = static_cast<uint16_t>(ticks - 1);  // CTC top: the period
    OCR1B = static_cast<uint16_t>(ticks - 1);  // compare B starts the conversions
    TIFR1 = _BV(OCF1A) | _BV(OCF1B);
    TIMSK1 = _BV(OCIE1B);
    g_adc_channel = 0;
    ADMUX = (ADMUX & 0xF0) | kAdcUp;
    TCCR1B = _BV(WGM12) | cs;  // CTC on OCR1A
  }
}

void configure_adc() {
  ADMUX = _BV(REFS0) | kAdcUp;  // AVcc (5 V) reference, A0: the ACS712 sensors' full range
  ADCSRB = 0;
  DIDR0 = _BV(ADC0D) | _BV(ADC1D);           // no digital input buffers on A0, A1
  // Enable, interrupt, prescaler 128 (125 kHz ADC clock, 104 us a conversion); single
  // conversions started by the Timer1 compare-B interrupt.
  ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
}

void configure_pwm() {
  // Timer2 phase-correct 8-bit PWM, clk/8: 16 MHz / 8 / 510 = 3.92 kHz (the L298N's bipolar
  // switches are too slow for more). analogWrite() sets the compare outputs.
  TCCR2A = _BV(WGM20);
  TCCR2B = _BV(CS21);
}

void apply_duty() {
  const int16_t pm = g_ctl.duty_permille();
  const bool fwd = pm >= 0;
  const int16_t mag = fwd ? pm : static_cast<int16_t>(-pm);
  const uint8_t pwm = static_cast<uint8_t>((static_cast<uint32_t>(mag) * 255UL + 500UL) / 1000UL);
  if (pwm == 0) {  // both inputs low, enable low: the motors coast
    analogWrite(kPinPwmUp, 0);
    analogWrite(kPinPwmDown, 0);
    digitalWrite(kPinIn1, LOW);
    digitalWrite(kPinIn2, LOW);
    digitalWrite(kPinIn3, LOW);
    digitalWrite(kPinIn4, LOW);
  } else {  // both motors the same way: the gearbox's output shafts turn in unison
    digitalWrite(kPinIn1, fwd ? HIGH : LOW);
    digitalWrite(kPinIn2, fwd ? LOW : HIGH);
    digitalWrite(kPinIn3, fwd ? HIGH : LOW);
    digitalWrite(kPinIn4, fwd ? LOW : HIGH);
    analogWrite(kPinPwmUp, pwm);
    analogWrite(kPinPwmDown, pwm);
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { g_duty_permille = pm; }
  digitalWrite(kPinLed, g_ctl.enabled() ? HIGH : LOW);
}

void send_frame(const bw::Frame& f) {
  uint8_t buf[bw::kMaxWireFrame];
  const size_t n = bw::encode(f, buf, sizeof buf);
  if (n > 0) bw_uart::write(buf, n);  // waits only while the TX ring is full
}

void send_status(uint32_t now) {
  if (g_overrun) {
    g_overrun = false;
    g_ctl.note_sample_overrun();
  }
  send_frame(g_ctl.status_frame(now, g_crank));
  g_last_status = now;
}

void send_reply(const bw::Reply& r) {
  bw::Frame f;
  if (r.ack) {
    f.type = bw::kAck;
    f.u.ack = r.ack_frame;
    send_frame(f);
  }
  if (r.nack) {
    f.type = bw::kNack;
    f.u.nack = r.nack_frame;
    send_frame(f);
  }
  if (r.ack || r.nack || r.status) apply_duty();  // a stop takes effect at once
  if (r.sample_rate_changed) configure_sample_timer(g_ctl.sample_rate_hz());
  if (r.hello) send_frame(g_ctl.hello_frame(micros()));
  if (r.status) send_status(micros());
}

// Sends queued samples, at most kMaxSamplesPerPass per loop pass: when the CPU or the link is
// saturated the ring would otherwise never empty and commands, ticks and status would starve.
const uint8_t kMaxSamplesPerPass = 2;

void send_samples() {
  const int wire = static_cast<int>(bw::kMaxWireFrame < 22 ? bw::kMaxWireFrame : 22);
  for (uint8_t sent = 0; sent < kMaxSamplesPerPass && g_tail != g_head; ++sent) {
    if (bw_uart::tx_free() < wire) return;  // never block on samples
    const RawSample& s = g_ring[g_tail];  // the ISR does not touch the tail slot
    bw::Frame f;
    f.type = bw::kSample;
    f.u.sample.seq = s.seq;
    f.u.sample.device_time_us = s.t_us;
    f.u.sample.adc_up = s.up;
    f.u.sample.adc_down = s.down;
    f.u.sample.duty_permille = s.duty;
    f.u.sample.phase = g_crank.phase_wire(s.t_us);
    g_tail = static_cast<uint8_t>((g_tail + 1) & (kRingSize - 1));
    send_frame(f);
  }
}

}  // namespace

// Sample clock: Timer1 compare match B starts the A0 conversion. (Starting it from this
// interrupt rather than by the ADC's hardware auto-trigger costs a few microseconds of jitter,
// irrelevant behind the 159 Hz RC filter, and runs identically in simavr, which does not model
// the timer auto-trigger.)
ISR(TIMER1_COMPB_vect) {
  if (g_adc_channel != 0 || (ADCSRA & _BV(ADSC))) {  // the previous pair is still converting
    ++g_seq;
    g_overrun = true;
    return;
  }
  g_adc_time = micros();
  ADCSRA |= _BV(ADSC);
}

// ADC conversion complete: A0 done -> start A1 at once; A1 done -> queue the pair.
ISR(ADC_vect) {
  const uint16_t v = ADC;
  if (g_adc_channel == 0) {
    g_adc_first = v;
    ADMUX = (ADMUX & 0xF0) | kAdcDown;
    g_adc_channel = 1;
    ADCSRA |= _BV(ADSC);
    return;
  }
  ADMUX = (ADMUX & 0xF0) | kAdcUp;
  g_adc_channel = 0;
  const uint32_t seq = g_seq++;
  const uint8_t next = static_cast<uint8_t>((g_head + 1) & (kRingSize - 1));
  if (next == g_tail) {  // the main loop is behind: drop, the host sees the seq gap
    g_overrun = true;
    return;
  }
  RawSample& s = g_ring[g_head];
  s.seq = seq;
  s.t_us = g_adc_time;
  s.up = g_adc_first;
  s.down = v;
  s.duty = g_duty_permille;
  g_head = next;
}

void setup() {
  pinMode(kPinIn1, OUTPUT);
  pinMode(kPinIn2, OUTPUT);
  pinMode(kPinIn3, OUTPUT);
  pinMode(kPinIn4, OUTPUT);
  pinMode(kPinLed, OUTPUT);
  pinMode(kPinHall, INPUT_PULLUP);
  configure_pwm();
  apply_duty();  // motors off
  bw_uart::init(kBaud);
  const uint8_t flush = 0;
  bw_uart::write(&flush, 1);  // a delimiter: ends a half-received frame on the host
  configure_adc();
  configure_sample_timer(g_ctl.sample_rate_hz());
  attachInterrupt(digitalPinToInterrupt(kPinHall), on_hall, FALLING);
  const uint32_t now = micros();
  send_frame(g_ctl.hello_frame(now));
  g_last_tick = now;
  send_status(now);
}

void loop() {
  uint8_t c;
  for (uint8_t budget = 64; budget > 0 && bw_uart::read(&c); --budget) {
    const bw::StreamDecoder::Result r = g_rx.feed(c);
    if (r == bw::StreamDecoder::kFrame) {
      send_reply(g_ctl.handle_command(g_rx.frame(), micros()));
    } else if (r == bw::StreamDecoder::kError) {
      send_reply(g_ctl.handle_bad_frame(g_rx.last_status(), g_rx.raw(),
                                        static_cast<unsigned>(g_rx.raw_length()), micros()));
    }
  }
  uint32_t hall_t;
  uint8_t hall_n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    hall_t = g_hall_time;
    hall_n = g_hall_count;
  }
  if (hall_n != g_hall_seen) {
    g_hall_seen = hall_n;
    g_crank.on_pulse(hall_t);
  }
  const uint32_t now = micros();
  if (now - g_last_tick >= kTickUs) {
    g_last_tick = now;
    const bw::Reply r = g_ctl.tick(now, g_crank);
    apply_duty();
    if (r.status) send_status(now);
  }
  send_samples();
  if (now - g_last_status >= kStatusUs) send_status(now);
}
