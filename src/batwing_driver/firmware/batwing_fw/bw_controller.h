// The firmware's logic, free of hardware: command handling (ACK/NACK), the linear frequency
// ramp, the heartbeat watchdog, the crank-frequency measurement and the speed loop. Time is
// passed in (device microseconds, uint32, wrap-safe differences), so the host tests run it on a
// fake clock. batwing_fw.ino only moves bytes, timestamps and ADC values in and duty out.
#ifndef BATWING_FW_BW_CONTROLLER_H
#define BATWING_FW_BW_CONTROLLER_H

#include <stdint.h>

#include "bw_config.h"
#include "bw_protocol.h"

namespace bw {

const char kFirmwareVersion[] = "1.0.0";

struct ControllerConfig {  // defaults: the device's facts in bw_config.h
  uint32_t watchdog_us = kWatchdogUs;    // no valid command for this long stops the motors
  float max_frequency_hz = kMaxFrequencyHz;  // SetFrequency above it: NACK OUT_OF_RANGE
  float max_duty = kMaxDuty;             // |duty| limit of both SetDuty and the speed loop
  // Feed-forward (open loop): duty = ff_offset + ff_duty_per_hz * f for f > 0. Defaults: the
  // Tamiya 70097 (FA-130 motors, 58:1) on an L298N from 6 V, loaded by the wing, reaches about
  // 3.6 Hz at full duty, and needs about 0.1 duty to overcome static friction.
  float ff_offset = 0.10f;
  float ff_duty_per_hz = 0.25f;
  // PI speed loop on the crank frequency, used while the crank sensor reports.
  float kp = 0.15f;                      // duty per Hz of error
  float ki = 0.40f;                      // duty per (Hz s)
  float integral_limit = 0.40f;          // anti-windup clamp on the integral term [duty]
  uint16_t sample_rate_hz = kDefaultSampleRateHz;
  uint16_t min_sample_rate_hz = kMinSampleRateHz;
  uint16_t max_sample_rate_hz = kMaxSampleRateHz;  // PROTOCOL.md "Throughput budget"
};

// Crank sensor: one pulse per output-shaft revolution (hall sensor and magnet on the crank).
class CrankTracker {
 public:
  static const uint32_t kMinPeriodUs = 20000UL;   // pulses closer than this are bounce (50 Hz)
  static const uint32_t kTimeoutUs = 2000000UL;   // no pulse for this long: not sensed

  CrankTracker() : last_us_(0), period_us_(0), pulses_(0) {}
  void on_pulse(uint32_t t_us);
  void reset() { pulses_ = 0; period_us_ = 0; }
  // Frequency and phase valid: two pulses seen, the last within kTimeoutUs before now_us.
  bool sensed(uint32_t now_us) const;
  // 1/period, falling as 1/(time since the last pulse) once that exceeds the period; 0 if not
  // sensed.
  float frequency_hz(uint32_t now_us) const;
  // Crank angle since the last pulse, 2 pi * elapsed / period, held just below 2 pi, in wire
  // units (65535 = 2 pi); kPhaseNone if not sensed. t_us may be a sample time before now.
  uint16_t phase_wire(uint32_t t_us) const;

 private:
  uint32_t last_us_;
  uint32_t period_us_;
  uint8_t pulses_;
};

// What the firmware sends after a command or a tick, in this order.
struct Reply {
  bool ack;           // an Ack for (ack_seq, ack_type)
  bool nack;          // the Nack in nack_frame
  bool hello;         // then a Hello
  bool status;        // then a Status (a state change)
  bool sample_rate_changed;  // reprogram the sample timer to sample_rate_hz()
  Ack ack_frame;
  Nack nack_frame;
};

class Controller {
 public:
  enum Mode { kModeFrequency = 0, kModeDuty = 1 };

  explicit Controller(const ControllerConfig& cfg = ControllerConfig());

  // A frame that decoded (a command: decode with kAcceptCommands) at now_us.
  Reply handle_command(const Frame& f, uint32_t now_us);
  // A frame that failed decoding with status s (raw, n: its unstuffed bytes if any).
  // Checks 1-4 count rx_errors and reply nothing; 5-8 NACK and stop the motors.
  Reply handle_bad_frame(DecodeStatus s, const uint8_t* raw, unsigned n, uint32_t now_us);
  // Ramp, watchdog and speed loop; call often (the firmware: every 2 ms). Returns a Reply whose
  // only possible content is status (the watchdog tripped).
  Reply tick(uint32_t now_us, const CrankTracker& crank);

  // Outputs.
  float duty() const { return duty_; }
  int16_t duty_permille() const;
  bool enabled() const { return enabled_; }
  bool watchdog_tripped() const { return watchdog_tripped_; }
  uint16_t watchdog_trips() const { return watchdog_trips_; }
  uint32_t rx_errors() const { return rx_errors_; }
  uint16_t sample_rate_hz() const { return sample_rate_hz_; }
  Mode mode() const { return mode_; }
  float target_hz() const { return f1_; }
  float setpoint_hz(uint32_t now_us) const;
  bool ramping(uint32_t now_us) const;

  void note_sample_overrun() { overrun_ = true; }
  // The Status frame now; clears the SAMPLE_OVERRUN latch.
  Frame status_frame(uint32_t now_us, const CrankTracker& crank);
  Frame hello_frame(uint32_t now_us) const;

 private:
  void stop_motors();
  void start_ramp(float target_hz, uint32_t ramp_us, uint32_t now_us, float from_hz);

  ControllerConfig cfg_;
  bool enabled_;
  bool watchdog_tripped_;
  bool invalid_command_;
  bool overrun_;
  bool closed_loop_;
  bool ticked_;
  Mode mode_;
  uint16_t watchdog_trips_;
  uint32_t rx_errors_;
  uint16_t sample_rate_hz_;
  uint32_t last_cmd_us_;
  uint32_t last_tick_us_;
  // Ramp: f(t) = f0 + (f1 - f0) * min(1, (t - t0) / ramp).
  float f0_;
  float f1_;
  uint32_t t0_us_;
  uint32_t ramp_us_;
  float duty_cmd_;    // SetDuty value (duty mode)
  float integral_;
  float duty_;
  float meas_hz_;     // last crank frequency seen by tick()
  bool meas_valid_;
};

}  // namespace bw

#endif  // BATWING_FW_BW_CONTROLLER_H
