#include "bw_controller.h"

#include <string.h>

namespace bw {

namespace {

inline float clampf(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }
inline uint16_t hz_to_mhz(float f) {
  if (!(f > 0.0f)) return 0;
  const float m = f * 1000.0f + 0.5f;
  return m >= 65535.0f ? 65535 : static_cast<uint16_t>(m);
}
const float kTwoPiWire = 65535.0f;  // wire units of one revolution

}  // namespace

// ---------------------------------------------------------------------------- CrankTracker

void CrankTracker::on_pulse(uint32_t t_us) {
  if (pulses_ > 0) {
    const uint32_t dt = t_us - last_us_;
    if (dt < kMinPeriodUs) return;  // bounce
    period_us_ = dt;
  }
  last_us_ = t_us;
  if (pulses_ < 2) ++pulses_;
}

bool CrankTracker::sensed(uint32_t now_us) const {
  return pulses_ >= 2 && static_cast<uint32_t>(now_us - last_us_) < kTimeoutUs;
}

float CrankTracker::frequency_hz(uint32_t now_us) const {
  if (!sensed(now_us)) return 0.0f;
  const uint32_t since = now_us - last_us_;
  const uint32_t p = since > period_us_ ? since : period_us_;
  return 1.0e6f / static_cast<float>(p);
}

uint16_t CrankTracker::phase_wire(uint32_t t_us) const {
  if (pulses_ < 2) return kPhaseNone;
  int32_t since_last = static_cast<int32_t>(t_us - last_us_);
  if (since_last < 0) {  // a sample taken just before the latest pulse: the previous turn
    since_last += static_cast<int32_t>(period_us_);
    if (since_last < 0) since_last = 0;
  }
  if (static_cast<uint32_t>(since_last) >= kTimeoutUs) return kPhaseNone;
  const uint32_t since = static_cast<uint32_t>(since_last);
  if (since >= period_us_) return 65534;  // late pulse: hold just below 2 pi
  const float ph = kTwoPiWire * static_cast<float>(since) / static_cast<float>(period_us_);
  const uint32_t w = static_cast<uint32_t>(ph + 0.5f);
  return w >= 65535 ? 65534 : static_cast<uint16_t>(w);
}

// ---------------------------------------------------------------------------- Controller

Controller::Controller(const ControllerConfig& cfg)
    : cfg_(cfg), enabled_(false), watchdog_tripped_(false), invalid_command_(false),
      overrun_(false), closed_loop_(false), ticked_(false), mode_(kModeFrequency),
      watchdog_trips_(0), rx_errors_(0), sample_rate_hz_(cfg.sample_rate_hz), last_cmd_us_(0),
      last_tick_us_(0), f0_(0.0f), f1_(0.0f), t0_us_(0), ramp_us_(0), duty_cmd_(0.0f),
      integral_(0.0f), duty_(0.0f), meas_hz_(0.0f), meas_valid_(false) {}

void Controller::stop_motors() {
  enabled_ = false;
  mode_ = kModeFrequency;
  f0_ = f1_ = 0.0f;
  ramp_us_ = 0;
  duty_cmd_ = 0.0f;
  integral_ = 0.0f;
  duty_ = 0.0f;
  closed_loop_ = false;
}

void Controller::start_ramp(float target_hz, uint32_t ramp_us, uint32_t now_us, float from_hz) {
  f0_ = from_hz;
  f1_ = target_hz;
  t0_us_ = now_us;
  ramp_us_ = ramp_us;
}

float Controller::setpoint_hz(uint32_t now_us) const {
  if (!enabled_ || mode_ != kModeFrequency) return 0.0f;
  const uint32_t el = now_us - t0_us_;
  if (ramp_us_ == 0 || el >= ramp_us_) return f1_;
  return f0_ + (f1_ - f0_) * (static_cast<float>(el) / static_cast<float>(ramp_us_));
}

bool Controller::ramping(uint32_t now_us) const {
  return enabled_ && mode_ == kModeFrequency && ramp_us_ != 0 && f0_ != f1_ &&
         static_cast<uint32_t>(now_us - t0_us_) < ramp_us_;
}

int16_t Controller::duty_permille() const {
  const float d = duty_ * 1000.0f;
  return static_cast<int16_t>(d >= 0.0f ? d + 0.5f : d - 0.5f);
}

Reply Controller::handle_command(const Frame& f, uint32_t now_us) {
  Reply r;
  memset(&r, 0, sizeof r);
  last_cmd_us_ = now_us;  // any valid command feeds the watchdog
  uint16_t seq = 0;
  uint8_t error = 0;
  const bool was_enabled = enabled_;
  switch (f.type) {
    case kSetFrequency: {
      seq = f.u.set_frequency.cmd_seq;
      // Divided, not multiplied by 0.001f: 6000 * 0.001f rounds to 6.0000005 in float32, and
      // the limit is compared in whole mHz, so that the limit itself is accepted.
      const float hz = static_cast<float>(f.u.set_frequency.frequency_mhz) / 1000.0f;
      if (!enabled_) {
        error = kErrNotEnabled;
      } else if (f.u.set_frequency.frequency_mhz > hz_to_mhz(cfg_.max_frequency_hz)) {
        error = kErrOutOfRange;
      } else {
        const float from = mode_ == kModeFrequency ? setpoint_hz(now_us)
                                                   : (meas_valid_ ? meas_hz_ : 0.0f);
        if (mode_ == kModeDuty) integral_ = 0.0f;
        mode_ = kModeFrequency;
        start_ramp(hz, static_cast<uint32_t>(f.u.set_frequency.ramp_ms) * 1000UL, now_us, from);
      }
      break;
    }
    case kSetEnable:
      seq = f.u.set_enable.cmd_seq;
      if (f.u.set_enable.enable) {
        if (!enabled_) {
          stop_motors();  // a clean start: frequency mode, 0 Hz
          enabled_ = true;
        }
        watchdog_tripped_ = false;
        invalid_command_ = false;
      } else {
        stop_motors();
      }
      if (f.u.set_enable.enable) r.status = true;  // clearing the trip flag is news too
      break;
    case kHeartbeat:
      seq = f.u.heartbeat.cmd_seq;
      break;
    case kIdentify:
      seq = f.u.identify.cmd_seq;
      r.hello = true;
      break;
    case kSetDuty: {
      seq = f.u.set_duty.cmd_seq;
      // Divided, as the frequency is: a limit given exactly in permille is accepted exactly.
      const float d = static_cast<float>(f.u.set_duty.duty_permille) / 1000.0f;
      if (!enabled_) {
        error = kErrNotEnabled;
      } else if (d > cfg_.max_duty || d < -cfg_.max_duty) {
        error = kErrOutOfRange;
      } else {
        mode_ = kModeDuty;
        duty_cmd_ = d;
        duty_ = d;  // at once
        integral_ = 0.0f;
      }
      break;
    }
    case kSetSampleRate:
      seq = f.u.set_sample_rate.cmd_seq;
      if (f.u.set_sample_rate.sample_rate_hz < cfg_.min_sample_rate_hz ||
          f.u.set_sample_rate.sample_rate_hz > cfg_.max_sample_rate_hz) {
        error = kErrOutOfRange;
      } else {
        sample_rate_hz_ = f.u.set_sample_rate.sample_rate_hz;
        r.sample_rate_changed = true;
        r.hello = true;
      }
      break;
    default:  // a device-to-host type decoded with kAcceptAll: not a command
      seq = 0;
      error = kErrUnknownType;
      break;
  }
  if (error != 0) {
    r.nack = true;
    r.hello = false;
    r.sample_rate_changed = false;
    r.nack_frame.cmd_seq = seq;
    r.nack_frame.cmd_type = f.type;
    r.nack_frame.error = error;
    if (error != kErrNotEnabled) {  // an invalid command stops the motors
      stop_motors();
      invalid_command_ = true;
    }
  } else {
    r.ack = true;
    r.ack_frame.cmd_seq = seq;
    r.ack_frame.cmd_type = f.type;
  }
  if (enabled_ != was_enabled) r.status = true;
  return r;
}

Reply Controller::handle_bad_frame(DecodeStatus s, const uint8_t* raw, unsigned n,
                                   uint32_t now_us) {
  (void)now_us;
  Reply r;
  memset(&r, 0, sizeof r);
  if (!nack_for(s, raw, n, &r.nack_frame)) {
    ++rx_errors_;  // untrusted: count only (the watchdog is not fed)
    return r;
  }
  const bool was_enabled = enabled_;
  r.nack = true;
  stop_motors();
  invalid_command_ = true;
  if (was_enabled) r.status = true;
  return r;
}

Reply Controller::tick(uint32_t now_us, const CrankTracker& crank) {
  Reply r;
  memset(&r, 0, sizeof r);
  float dt = 0.0f;
  if (ticked_) dt = clampf(static_cast<float>(now_us - last_tick_us_) * 1e-6f, 0.0f, 0.1f);
  ticked_ = true;
  last_tick_us_ = now_us;
  meas_valid_ = crank.sensed(now_us);
  meas_hz_ = crank.frequency_hz(now_us);

  if (enabled_ && static_cast<uint32_t>(now_us - last_cmd_us_) > cfg_.watchdog_us) {
    stop_motors();
    watchdog_tripped_ = true;
    if (watchdog_trips_ < 0xFFFF) ++watchdog_trips_;
    r.status = true;
    return r;
  }
  closed_loop_ = false;
  if (!enabled_) {
    duty_ = 0.0f;
    return r;
  }
  if (mode_ == kModeDuty) {
    duty_ = duty_cmd_;
    return r;
  }
  const float fset = setpoint_hz(now_us);
  if (fset <= 0.0f) {
    duty_ = 0.0f;
    integral_ = 0.0f;
    return r;
  }
  float d = cfg_.ff_offset + cfg_.ff_duty_per_hz * fset;
  if (meas_valid_) {
    const float e = fset - meas_hz_;
    integral_ = clampf(integral_ + cfg_.ki * e * dt, -cfg_.integral_limit, cfg_.integral_limit);
    d += cfg_.kp * e + integral_;
    closed_loop_ = true;
  } else {
    integral_ = 0.0f;
  }
  duty_ = clampf(d, 0.0f, cfg_.max_duty);
  return r;
}

Frame Controller::status_frame(uint32_t now_us, const CrankTracker& crank) {
  Frame f;
  memset(&f, 0, sizeof f);
  f.type = kStatus;
  Status& s = f.u.status;
  s.device_time_us = now_us;
  s.state = static_cast<uint8_t>((enabled_ ? kStateEnabled : 0) |
                                 (watchdog_tripped_ ? kStateWatchdogTripped : 0));
  uint16_t flags = 0;
  if (crank.sensed(now_us)) flags |= kFlagCrankSensed;
  if (closed_loop_ && enabled_) flags |= kFlagClosedLoop;
  if (enabled_ && mode_ == kModeDuty) flags |= kFlagDutyMode;
  if (ramping(now_us)) flags |= kFlagRamping;
  if (overrun_) flags |= kFlagSampleOverrun;
  if (invalid_command_) flags |= kFlagInvalidCommand;
  s.flags = flags;
  s.frequency_cmd_mhz = enabled_ && mode_ == kModeFrequency ? hz_to_mhz(f1_) : 0;
  s.frequency_meas_mhz = hz_to_mhz(crank.frequency_hz(now_us));
  s.frequency_setpoint_mhz = hz_to_mhz(setpoint_hz(now_us));
  s.duty_permille = duty_permille();
  s.watchdog_trips = watchdog_trips_;
  s.rx_errors = rx_errors_;
  overrun_ = false;
  return f;
}

Frame Controller::hello_frame(uint32_t now_us) const {
  Frame f;
  memset(&f, 0, sizeof f);
  f.type = kHello;
  f.u.hello.device_time_us = now_us;
  f.u.hello.sample_rate_hz = sample_rate_hz_;
  f.u.hello.protocol_version = kProtocolVersion;
  strncpy(f.u.hello.firmware_version, kFirmwareVersion, kFirmwareVersionLen);
  return f;
}

}  // namespace bw
