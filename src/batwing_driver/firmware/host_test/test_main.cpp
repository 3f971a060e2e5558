// Host tests of the firmware's codec and logic (g++, no Arduino). Run by
// src/batwing_driver/test/test_firmware_host.py:
//   test_main <path to test/vectors/frames.json>     all tests, exit 0 if all pass
//   test_main --decode                               stdin: wire hex per line; stdout: the
//                                                    decoded payload integers (cross-check)
//   test_main --ramp                                 the controller's ramp on a command script
//   test_main --script                               the firmware's loop on a timed byte script
//                                                    (compared with the Python firmware)
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "bw_cobs.h"
#include "bw_controller.h"
#include "bw_crc16.h"
#include "bw_protocol.h"
#include "json_mini.h"

namespace {

int g_checks = 0;
int g_failures = 0;
std::string g_test;

#define CHECK(cond)                                                                       \
  do {                                                                                    \
    ++g_checks;                                                                           \
    if (!(cond)) {                                                                        \
      ++g_failures;                                                                       \
      std::fprintf(stderr, "FAIL [%s] %s:%d: %s\n", g_test.c_str(), __FILE__, __LINE__, #cond); \
    }                                                                                     \
  } while (0)

#define CHECK_MSG(cond, msg)                                                              \
  do {                                                                                    \
    ++g_checks;                                                                           \
    if (!(cond)) {                                                                        \
      ++g_failures;                                                                       \
      std::fprintf(stderr, "FAIL [%s] %s:%d: %s (%s)\n", g_test.c_str(), __FILE__, __LINE__, \
                   #cond, std::string(msg).c_str());                                      \
    }                                                                                     \
  } while (0)

#define CHECK_NEAR(a, b, tol) CHECK_MSG(std::fabs((a) - (b)) <= (tol),                    \
    std::to_string(a) + " vs " + std::to_string(b))

std::vector<uint8_t> unhex(const std::string& h) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < h.size(); i += 2) {
    out.push_back(static_cast<uint8_t>(std::stoul(h.substr(i, 2), nullptr, 16)));
  }
  return out;
}

std::string tohex(const uint8_t* p, size_t n) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (size_t i = 0; i < n; ++i) {
    s += d[p[i] >> 4];
    s += d[p[i] & 15];
  }
  return s;
}

// Payload integers of a frame in wire order (the vectors' "payload"); Hello's string apart.
std::vector<long long> payload_ints(const bw::Frame& f, std::string* text) {
  switch (f.type) {
    case bw::kHello:
      *text = f.u.hello.firmware_version;
      return {f.u.hello.device_time_us, f.u.hello.sample_rate_hz, f.u.hello.protocol_version};
    case bw::kSample: {
      const bw::Sample& s = f.u.sample;
      return {s.seq, s.device_time_us, s.adc_up, s.adc_down, s.duty_permille, s.phase};
    }
    case bw::kStatus: {
      const bw::Status& s = f.u.status;
      return {s.device_time_us, s.state, s.flags, s.frequency_cmd_mhz, s.frequency_meas_mhz,
              s.frequency_setpoint_mhz, s.duty_permille, s.watchdog_trips, s.rx_errors};
    }
    case bw::kAck: return {f.u.ack.cmd_seq, f.u.ack.cmd_type};
    case bw::kNack: return {f.u.nack.cmd_seq, f.u.nack.cmd_type, f.u.nack.error};
    case bw::kSetFrequency:
      return {f.u.set_frequency.cmd_seq, f.u.set_frequency.frequency_mhz,
              f.u.set_frequency.ramp_ms};
    case bw::kSetEnable: return {f.u.set_enable.cmd_seq, f.u.set_enable.enable};
    case bw::kHeartbeat: return {f.u.heartbeat.cmd_seq};
    case bw::kIdentify: return {f.u.identify.cmd_seq};
    case bw::kSetDuty: return {f.u.set_duty.cmd_seq, f.u.set_duty.duty_permille};
    case bw::kSetSampleRate:
      return {f.u.set_sample_rate.cmd_seq, f.u.set_sample_rate.sample_rate_hz};
  }
  return {};
}

bw::Frame frame_from_payload(uint8_t type, const json::Value& pl) {
  bw::Frame f;
  std::memset(&f, 0, sizeof f);
  f.type = type;
  auto at = [&](size_t i) { return pl[i].i(); };
  switch (type) {
    case bw::kHello:
      f.u.hello.device_time_us = static_cast<uint32_t>(at(0));
      f.u.hello.sample_rate_hz = static_cast<uint16_t>(at(1));
      f.u.hello.protocol_version = static_cast<uint8_t>(at(2));
      std::strncpy(f.u.hello.firmware_version, pl[3].s().c_str(), bw::kFirmwareVersionLen);
      break;
    case bw::kSample:
      f.u.sample = {static_cast<uint32_t>(at(0)), static_cast<uint32_t>(at(1)),
                    static_cast<uint16_t>(at(2)), static_cast<uint16_t>(at(3)),
                    static_cast<int16_t>(at(4)), static_cast<uint16_t>(at(5))};
      break;
    case bw::kStatus:
      f.u.status = {static_cast<uint32_t>(at(0)), static_cast<uint8_t>(at(1)),
                    static_cast<uint16_t>(at(2)), static_cast<uint16_t>(at(3)),
                    static_cast<uint16_t>(at(4)), static_cast<uint16_t>(at(5)),
                    static_cast<int16_t>(at(6)), static_cast<uint16_t>(at(7)),
                    static_cast<uint32_t>(at(8))};
      break;
    case bw::kAck:
      f.u.ack = {static_cast<uint16_t>(at(0)), static_cast<uint8_t>(at(1))};
      break;
    case bw::kNack:
      f.u.nack = {static_cast<uint16_t>(at(0)), static_cast<uint8_t>(at(1)),
                  static_cast<uint8_t>(at(2))};
      break;
    case bw::kSetFrequency:
      f.u.set_frequency = {static_cast<uint16_t>(at(0)), static_cast<uint16_t>(at(1)),
                           static_cast<uint16_t>(at(2))};
      break;
    case bw::kSetEnable:
      f.u.set_enable = {static_cast<uint16_t>(at(0)), static_cast<uint8_t>(at(1))};
      break;
    case bw::kHeartbeat: f.u.heartbeat.cmd_seq = static_cast<uint16_t>(at(0)); break;
    case bw::kIdentify: f.u.identify.cmd_seq = static_cast<uint16_t>(at(0)); break;
    case bw::kSetDuty:
      f.u.set_duty = {static_cast<uint16_t>(at(0)), static_cast<int16_t>(at(1))};
      break;
    case bw::kSetSampleRate:
      f.u.set_sample_rate = {static_cast<uint16_t>(at(0)), static_cast<uint16_t>(at(1))};
      break;
  }
  return f;
}

int error_code(const std::string& name) {
  static const char* names[] = {"", "BAD_CRC", "UNKNOWN_TYPE", "BAD_LENGTH", "OUT_OF_RANGE",
                                "NOT_ENABLED", "BUSY", "BAD_VERSION"};
  for (int i = 1; i < 8; ++i) {
    if (name == names[i]) return i;
  }
  return -1;
}

// ------------------------------------------------------------------------------ vectors

void test_crc(const json::Value& v) {
  g_test = "crc";
  for (const auto& c : v["crc"].arr) {
    const auto data = unhex(c["input_hex"].s());
    CHECK(bw::crc16(data.data(), data.size()) == c["crc"].i());
  }
}

void test_cobs(const json::Value& v) {
  g_test = "cobs";
  for (const auto& c : v["cobs"].arr) {
    const auto raw = unhex(c["raw"].s());
    const auto enc = unhex(c["encoded"].s());
    std::vector<uint8_t> out(bw::cobs_max_encoded(raw.size()));
    const size_t n = bw::cobs_encode(raw.data(), raw.size(), out.data(), out.size());
    CHECK_MSG(tohex(out.data(), n) == c["encoded"].s(), c["raw"].s().substr(0, 16));
    std::vector<uint8_t> back(raw.size() + 1);
    const long m = bw::cobs_decode(enc.data(), enc.size(), back.data(), back.size());
    CHECK(m == static_cast<long>(raw.size()));
    CHECK(m >= 0 && (raw.empty() || std::memcmp(back.data(), raw.data(), raw.size()) == 0));
  }
}

void test_frames(const json::Value& v) {
  for (const auto& c : v["frames"].arr) {
    g_test = "frame " + c["name"].s();
    const auto wire = unhex(c["wire"].s());
    CHECK(!wire.empty() && wire.back() == 0);
    bw::Frame f;
    const bw::DecodeStatus st = bw::decode_encoded(wire.data(), wire.size() - 1, &f);
    CHECK_MSG(st == bw::kDecodeOk, bw::decode_status_name(st));
    CHECK(f.type == c["type_id"].i());
    std::string text;
    const auto ints = payload_ints(f, &text);
    const auto& pl = c["payload"];
    size_t nint = pl.size();
    if (f.type == bw::kHello) {
      --nint;
      CHECK(text == pl[3].s());
    }
    CHECK(ints.size() == nint);
    for (size_t i = 0; i < nint && i < ints.size(); ++i) {
      CHECK_MSG(ints[i] == pl[i].i(), "field " + std::to_string(i));
    }
    // Encode from the payload integers: byte-identical to the Python codec.
    const bw::Frame g = frame_from_payload(static_cast<uint8_t>(c["type_id"].i()), pl);
    uint8_t out[bw::kMaxWireFrame];
    const size_t n = bw::encode(g, out, sizeof out);
    CHECK_MSG(tohex(out, n) == c["wire"].s(), tohex(out, n));
    // The device accepts exactly the command types.
    bw::Frame h;
    const bw::DecodeStatus sd =
        bw::decode_encoded(wire.data(), wire.size() - 1, &h, bw::kAcceptCommands);
    CHECK(sd == (bw::is_command_type(f.type) ? bw::kDecodeOk : bw::kDecodeType));
  }
}

void test_must_fail(const json::Value& v) {
  for (const auto& c : v["must_fail"].arr) {
    g_test = "must_fail " + c["name"].s();
    const auto wire = unhex(c["wire"].s());
    const std::string reason = c["reason"].s();
    // Stream decoder, host side (all types).
    bw::StreamDecoder host(bw::kAcceptAll);
    int frames = 0;
    int errors = 0;
    bw::DecodeStatus last = bw::kDecodeOk;
    for (uint8_t b : wire) {
      const auto r = host.feed(b);
      if (r == bw::StreamDecoder::kFrame) ++frames;
      if (r == bw::StreamDecoder::kError) {
        ++errors;
        last = host.last_status();
      }
    }
    CHECK(frames == 0);
    if (reason == "empty") {
      CHECK(errors == 0 && host.framing_errors == 0 && host.bytes_discarded == 0);
      continue;
    }
    CHECK(errors == 1);
    CHECK_MSG(reason == bw::decode_status_name(last), bw::decode_status_name(last));
    CHECK(host.crc_errors + host.framing_errors == 1);
    CHECK((host.crc_errors == 1) == (reason == "crc"));
    CHECK(host.bytes_discarded == wire.size() - 1);
    // The device: its stream decoder and the controller's reply.
    bw::StreamDecoder dev(bw::kAcceptCommands);
    bw::Controller ctl;
    bw::Frame en;
    en.type = bw::kSetEnable;
    en.u.set_enable = {1, 1};
    ctl.handle_command(en, 0);
    bw::Reply reply;
    std::memset(&reply, 0, sizeof reply);
    bool got = false;
    for (uint8_t b : wire) {
      const auto r = dev.feed(b);
      if (r == bw::StreamDecoder::kError) {
        reply = ctl.handle_bad_frame(dev.last_status(), dev.raw(),
                                     static_cast<unsigned>(dev.raw_length()), 1000);
        got = true;
      } else if (r == bw::StreamDecoder::kFrame) {
        reply = ctl.handle_command(dev.frame(), 1000);
        got = true;
      }
    }
    CHECK(got);
    const json::Value& nk = c["nack"];
    if (nk.is_null()) {
      CHECK(!reply.nack && !reply.ack);
      CHECK(ctl.rx_errors() == 1);
      CHECK(ctl.enabled());  // noise does not stop the motors
    } else {
      CHECK(reply.nack && !reply.ack);
      CHECK(reply.nack_frame.cmd_seq == nk["cmd_seq"].i());
      CHECK(reply.nack_frame.cmd_type == nk["cmd_type"].i());
      CHECK_MSG(reply.nack_frame.error == error_code(nk["error"].s()),
                std::to_string(reply.nack_frame.error));
      CHECK(!ctl.enabled());  // an invalid command stops the motors
      CHECK(ctl.rx_errors() == 0);
    }
  }
}

void test_stream(const json::Value& v) {
  g_test = "stream";
  const auto& s = v["stream"];
  const auto data = unhex(s["wire"].s());
  bw::StreamDecoder d;
  std::vector<uint8_t> types;
  for (uint8_t b : data) {
    if (d.feed(b) == bw::StreamDecoder::kFrame) types.push_back(d.frame().type);
  }
  const char* names[] = {"Hello", "Sample", "Status", "Ack", "Nack"};
  CHECK(types.size() == s["frames"].size());
  for (size_t i = 0; i < types.size() && i < s["frames"].size(); ++i) {
    CHECK(s["frames"][i].s() == names[types[i] - 0x81]);
  }
  CHECK(d.frames_ok == s["frames_ok"].i());
  CHECK(d.crc_errors == s["crc_errors"].i());
  CHECK(d.framing_errors == s["framing_errors"].i());
  CHECK(d.bytes_discarded == s["bytes_discarded"].i());
}

// ------------------------------------------------------------------------------ logic

bw::Frame cmd_enable(uint16_t seq, bool on) {
  bw::Frame f;
  std::memset(&f, 0, sizeof f);
  f.type = bw::kSetEnable;
  f.u.set_enable = {seq, static_cast<uint8_t>(on ? 1 : 0)};
  return f;
}
bw::Frame cmd_freq(uint16_t seq, double hz, double ramp_s) {
  bw::Frame f;
  std::memset(&f, 0, sizeof f);
  f.type = bw::kSetFrequency;
  f.u.set_frequency = {seq, static_cast<uint16_t>(std::lround(hz * 1000)),
                       static_cast<uint16_t>(std::lround(ramp_s * 1000))};
  return f;
}
bw::Frame cmd_seq_only(uint8_t type, uint16_t seq) {
  bw::Frame f;
  std::memset(&f, 0, sizeof f);
  f.type = type;
  f.u.heartbeat.cmd_seq = seq;
  return f;
}
bw::Frame cmd_duty(uint16_t seq, int permille) {
  bw::Frame f;
  std::memset(&f, 0, sizeof f);
  f.type = bw::kSetDuty;
  f.u.set_duty = {seq, static_cast<int16_t>(permille)};
  return f;
}
bw::Frame cmd_rate(uint16_t seq, uint16_t hz) {
  bw::Frame f;
  std::memset(&f, 0, sizeof f);
  f.type = bw::kSetSampleRate;
  f.u.set_sample_rate = {seq, hz};
  return f;
}
const uint32_t kS = 1000000UL;

// The FlapCommand / twin schedule semantics, written out independently of the controller.
double ramp_reference(double f0, double f1, double t0, double ramp, double t) {
  if (ramp <= 0 || t >= t0 + ramp) return f1;
  return f0 + (f1 - f0) * (t - t0) / ramp;
}

void test_ramp() {
  g_test = "ramp";
  bw::Controller c;
  bw::CrankTracker crank;
  CHECK(c.handle_command(cmd_enable(1, true), 0).ack);
  bw::Reply r = c.handle_command(cmd_freq(2, 2.0, 1.0), 1 * kS);
  CHECK(r.ack && r.ack_frame.cmd_seq == 2 && r.ack_frame.cmd_type == bw::kSetFrequency);
  for (double t = 1.0; t <= 2.2; t += 0.05) {
    const uint32_t us = static_cast<uint32_t>(std::lround(t * 1e6));
    CHECK_NEAR(c.setpoint_hz(us), ramp_reference(0, 2, 1, 1, t), 1e-4);
  }
  CHECK(c.ramping(static_cast<uint32_t>(1.5 * kS)));
  CHECK(!c.ramping(static_cast<uint32_t>(2.1 * kS)));
  // A new command mid-ramp starts from the set-point at that moment.
  bw::Controller d;
  d.handle_command(cmd_enable(1, true), 0);
  d.handle_command(cmd_freq(2, 2.0, 1.0), 0);
  d.handle_command(cmd_freq(3, 3.0, 1.0), kS / 4);  // set-point 0.5 Hz then
  CHECK_NEAR(d.setpoint_hz(kS / 4), 0.5, 1e-4);
  CHECK_NEAR(d.setpoint_hz(kS / 4 + kS / 2), ramp_reference(0.5, 3.0, 0.25, 1.0, 0.75), 1e-4);
  CHECK_NEAR(d.setpoint_hz(2 * kS), 3.0, 1e-6);
  // Ramp to 0: duty 0 at the end, still enabled.
  d.handle_command(cmd_freq(4, 0.0, 0.5), 2 * kS);
  d.tick(2 * kS + 100000, crank);
  CHECK(d.duty() > 0);
  d.handle_command(cmd_seq_only(bw::kHeartbeat, 5), 2 * kS + 400000);
  d.tick(2 * kS + 510000, crank);
  CHECK(d.duty() == 0.0f && d.enabled());
  // Step (ramp 0) and the time-wrap of micros().
  bw::Controller w;
  const uint32_t t0 = 0xFFFFFFFFUL - 100000UL;
  w.handle_command(cmd_enable(1, true), t0);
  w.handle_command(cmd_freq(2, 1.0, 0.2), t0);
  const uint32_t t1 = static_cast<uint32_t>(t0 + 150000UL);  // wraps past 2^32 us
  CHECK(t1 < t0);
  CHECK_NEAR(w.setpoint_hz(t1), 0.75, 1e-4);
  w.handle_command(cmd_freq(3, 2.5, 0.0), t1);
  CHECK_NEAR(w.setpoint_hz(t1), 2.5, 1e-6);
}

void test_watchdog() {
  g_test = "watchdog";
  bw::Controller c;
  bw::CrankTracker crank;
  c.handle_command(cmd_enable(1, true), 0);
  c.handle_command(cmd_freq(2, 2.0, 0.0), 0);
  uint32_t t = 0;
  for (int i = 0; i < 10; ++i) {  // heartbeats at 10 Hz: never trips
    for (int k = 0; k < 50; ++k) {
      t += 2000;
      CHECK(!c.tick(t, crank).status);
    }
    c.handle_command(cmd_seq_only(bw::kHeartbeat, static_cast<uint16_t>(10 + i)), t);
  }
  CHECK(c.enabled() && c.duty() > 0);
  const uint32_t last = t;
  CHECK(!c.tick(last + 300000UL, crank).status);  // exactly the timeout: not yet
  CHECK(c.enabled());
  const bw::Reply r = c.tick(last + 300001UL, crank);
  CHECK(r.status);
  CHECK(!c.enabled() && c.duty() == 0.0f && c.watchdog_tripped() && c.watchdog_trips() == 1);
  bw::Frame st = c.status_frame(last + 300001UL, crank);
  CHECK(st.u.status.state == bw::kStateWatchdogTripped && st.u.status.watchdog_trips == 1);
  CHECK(st.u.status.duty_permille == 0);
  // Still tripped: a frequency command is refused (NOT_ENABLED) until SetEnable(1).
  bw::Reply n = c.handle_command(cmd_freq(3, 2.0, 0.0), last + 400000UL);
  CHECK(n.nack && n.nack_frame.error == bw::kErrNotEnabled);
  CHECK(!c.tick(last + 900000UL, crank).status);  // disabled: the watchdog does not run
  CHECK(c.handle_command(cmd_enable(4, true), last + 1000000UL).ack);
  CHECK(!c.watchdog_tripped() && c.enabled() && c.target_hz() == 0.0f);
  // Other commands feed it too.
  c.handle_command(cmd_freq(5, 1.0, 0.0), last + 1200000UL);
  CHECK(!c.tick(last + 1450000UL, crank).status && c.enabled());
}

void test_commands() {
  g_test = "commands";
  bw::CrankTracker crank;
  bw::Controller c;
  bw::Reply r = c.handle_command(cmd_freq(1, 1.0, 0.0), 0);
  CHECK(r.nack && r.nack_frame.error == bw::kErrNotEnabled && r.nack_frame.cmd_seq == 1);
  r = c.handle_command(cmd_duty(2, 500), 0);
  CHECK(r.nack && r.nack_frame.error == bw::kErrNotEnabled);
  r = c.handle_command(cmd_freq(2, 7.0, 0.0), 0);  // disabled is checked before the range
  CHECK(r.nack && r.nack_frame.error == bw::kErrNotEnabled);
  CHECK(!(c.status_frame(0, crank).u.status.flags & bw::kFlagInvalidCommand));
  r = c.handle_command(cmd_seq_only(bw::kIdentify, 3), 0);
  CHECK(r.ack && r.hello && r.ack_frame.cmd_type == bw::kIdentify);
  bw::Frame h = c.hello_frame(5);
  CHECK(h.u.hello.sample_rate_hz == 500 && h.u.hello.protocol_version == 1);
  CHECK(std::strcmp(h.u.hello.firmware_version, bw::kFirmwareVersion) == 0);
  r = c.handle_command(cmd_enable(4, true), 0);
  CHECK(r.ack && r.status && c.enabled());
  // SetEnable(1) while enabled is idempotent: a running ramp is not reset.
  c.handle_command(cmd_freq(40, 2.0, 1.0), 0);
  CHECK(c.handle_command(cmd_enable(41, true), 500000UL).ack);
  CHECK_NEAR(c.setpoint_hz(500000UL), 1.0, 1e-4);
  CHECK(c.target_hz() == 2.0f);
  // Out of range frequency: NACK and stop.
  c.handle_command(cmd_freq(5, 2.0, 0.0), 0);
  c.tick(1000, crank);
  CHECK(c.duty() > 0.5f);
  r = c.handle_command(cmd_freq(6, 6.001, 0.0), 2000);
  CHECK(r.nack && r.nack_frame.error == bw::kErrOutOfRange && r.status);
  CHECK(!c.enabled() && c.duty() == 0.0f);
  CHECK(c.status_frame(2000, crank).u.status.flags & bw::kFlagInvalidCommand);
  CHECK(c.handle_command(cmd_enable(7, true), 3000).ack);
  CHECK(!(c.status_frame(3000, crank).u.status.flags & bw::kFlagInvalidCommand));
  // Duty mode: at once, both signs; then back to frequency mode.
  r = c.handle_command(cmd_duty(8, -400), 4000);
  CHECK(r.ack && std::fabs(c.duty() + 0.4f) < 1e-6 && c.duty_permille() == -400);
  c.tick(6000, crank);
  CHECK(c.duty_permille() == -400);
  CHECK(c.status_frame(6000, crank).u.status.flags & bw::kFlagDutyMode);
  r = c.handle_command(cmd_freq(9, 1.0, 1.0), 8000);
  CHECK(r.ack && c.mode() == bw::Controller::kModeFrequency);
  CHECK_NEAR(c.setpoint_hz(8000), 0.0, 1e-6);  // no crank sensed: from 0
  // Sample rate.
  r = c.handle_command(cmd_rate(10, 9), 9000);
  CHECK(r.nack && r.nack_frame.error == bw::kErrOutOfRange && !c.enabled());
  r = c.handle_command(cmd_rate(11, 2001), 9000);
  CHECK(r.nack && r.nack_frame.error == bw::kErrOutOfRange);
  r = c.handle_command(cmd_rate(12, 2000), 9000);
  CHECK(r.ack && r.hello && r.sample_rate_changed && c.sample_rate_hz() == 2000);
  // Disable stops at once.
  c.handle_command(cmd_enable(13, true), 10000);
  c.handle_command(cmd_duty(14, 300), 10000);
  r = c.handle_command(cmd_enable(15, false), 11000);
  CHECK(r.ack && r.status && !c.enabled() && c.duty() == 0.0f);
  // A bad-CRC frame only counts.
  c.handle_command(cmd_enable(16, true), 12000);
  c.handle_command(cmd_duty(17, 300), 12000);
  r = c.handle_bad_frame(bw::kDecodeCrc, nullptr, 0, 13000);
  CHECK(!r.ack && !r.nack && c.enabled() && c.rx_errors() == 1);
  CHECK(c.status_frame(13000, crank).u.status.rx_errors == 1);
  // Status fields.
  c.note_sample_overrun();
  bw::Frame s = c.status_frame(14000, crank);
  CHECK(s.u.status.flags & bw::kFlagSampleOverrun);
  CHECK(s.u.status.state == bw::kStateEnabled && s.u.status.duty_permille == 300);
  CHECK(!(c.status_frame(15000, crank).u.status.flags & bw::kFlagSampleOverrun));
  // A Status encodes into a frame the protocol accepts.
  uint8_t wire[bw::kMaxWireFrame];
  const size_t n = bw::encode(s, wire, sizeof wire);
  bw::Frame back;
  CHECK(n == 27 && bw::decode_encoded(wire, n - 1, &back) == bw::kDecodeOk);
}

void test_crank() {
  g_test = "crank";
  bw::CrankTracker k;
  CHECK(!k.sensed(0) && k.phase_wire(0) == bw::kPhaseNone && k.frequency_hz(0) == 0.0f);
  k.on_pulse(1000000UL);
  CHECK(!k.sensed(1000001UL));
  k.on_pulse(1005000UL);  // bounce, ignored
  k.on_pulse(1400000UL);
  CHECK(k.sensed(1400000UL));
  CHECK_NEAR(k.frequency_hz(1500000UL), 2.5, 1e-4);
  CHECK(std::abs(static_cast<int>(k.phase_wire(1500000UL)) - 16384) <= 1);
  CHECK(k.phase_wire(1400000UL) == 0);
  // A sample stamped 100 ms before the latest pulse lies 3/4 into the previous turn.
  CHECK(std::abs(static_cast<int>(k.phase_wire(1300000UL)) - 49151) <= 1);
  CHECK(k.phase_wire(1900000UL) == 65534);           // late: held below 2 pi
  CHECK_NEAR(k.frequency_hz(2000000UL), 1.0 / 0.6, 1e-3);  // and the frequency falls
  CHECK(!k.sensed(3400000UL) && k.phase_wire(3400000UL) == bw::kPhaseNone);
}

// Closed loop against a first-order motor+wing model whose static map differs from the
// feed-forward, so only the integral action reaches the set-point.
double run_plant(bool sensor, double target_hz, double* open_err) {
  bw::Controller c;
  bw::CrankTracker crank;
  c.handle_command(cmd_enable(1, true), 0);
  c.handle_command(cmd_freq(2, target_hz, 1.0), 0);
  double f = 0.0;      // crank frequency [Hz]
  double rev = 0.0;    // crank revolutions
  const double tau = 0.25;
  const double dt = 0.002;
  double err_sum = 0.0;
  int err_n = 0;
  for (int i = 1; i <= 5000; ++i) {  // 10 s
    const uint32_t us = static_cast<uint32_t>(i) * 2000UL;
    if (i % 50 == 0) c.handle_command(cmd_seq_only(bw::kHeartbeat, 3), us);
    c.tick(us, crank);
    const double d = c.duty();
    const double f_ss = d > 0.15 ? (d - 0.15) / 0.20 : 0.0;  // the "real" motor map
    f += (f_ss - f) * dt / tau;
    const double before = std::floor(rev);
    rev += f * dt;
    if (sensor && std::floor(rev) > before) crank.on_pulse(us);
    if (i > 4000) {
      err_sum += std::fabs(f - target_hz);
      ++err_n;
    }
  }
  *open_err = err_sum / err_n;
  return f;
}

void test_speed_loop() {
  g_test = "speed_loop";
  double err_closed = 0.0;
  double err_open = 0.0;
  const double fc = run_plant(true, 2.0, &err_closed);
  const double fo = run_plant(false, 2.0, &err_open);
  CHECK_MSG(err_closed < 0.04, std::to_string(err_closed) + " Hz closed-loop error");
  CHECK_MSG(err_open > 0.2, std::to_string(err_open) + " Hz open-loop error");
  CHECK(fc > 1.9 && fc < 2.1);
  CHECK(fo > 0.0);
}

int run_all(const std::string& path) {
  std::ifstream in(path);
  if (!in) {
    std::fprintf(stderr, "cannot open %s\n", path.c_str());
    return 2;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  const json::Value v = json::parse(ss.str());
  g_test = "version";
  CHECK(v["protocol_version"].i() == bw::kProtocolVersion);
  CHECK(v["max_raw_frame"].i() == static_cast<long long>(bw::kMaxRawFrame));
  CHECK(v["max_encoded_frame"].i() == static_cast<long long>(bw::kMaxEncodedFrame));
  test_crc(v);
  test_cobs(v);
  test_frames(v);
  test_must_fail(v);
  test_stream(v);
  test_ramp();
  test_watchdog();
  test_commands();
  test_crank();
  test_speed_loop();
  std::printf("%d checks, %d failures\n", g_checks, g_failures);
  return g_failures == 0 ? 0 : 1;
}

// stdin: one wire frame in hex per line; stdout per line: "ok <type> <ints...> [text]" or
// "err <reason>".
int decode_lines() {
  std::string line;
  while (std::getline(std::cin, line)) {
    const auto wire = unhex(line);
    bw::Frame f;
    const bw::DecodeStatus st =
        wire.empty() ? bw::kDecodeTruncated
                     : bw::decode_encoded(wire.data(), wire.size() - 1, &f);
    if (st != bw::kDecodeOk) {
      std::printf("err %s\n", bw::decode_status_name(st));
      continue;
    }
    std::string text;
    std::printf("ok %d", f.type);
    for (long long x : payload_ints(f, &text)) std::printf(" %lld", x);
    if (f.type == bw::kHello) std::printf(" %s", text.c_str());
    uint8_t out[bw::kMaxWireFrame];
    const size_t n = bw::encode(f, out, sizeof out);
    std::printf(" %s\n", tohex(out, n).c_str());
  }
  return 0;
}

// stdin: "cmd <t_us> <mHz> <ms>" (a SetFrequency at t) or "at <t_us>"; stdout per "at": the
// controller's ramped set-point [Hz]. Enabled at t = 0. For the cross-check against the twin's
// FlapSchedule (test_firmware_host.py).
int ramp_lines() {
  bw::Controller c;
  c.handle_command(cmd_enable(1, true), 0);
  std::string word;
  unsigned long long t = 0, mhz = 0, ms = 0;
  uint16_t seq = 2;
  while (std::cin >> word) {
    if (word == "cmd" && std::cin >> t >> mhz >> ms) {
      bw::Frame f = cmd_freq(seq++, 0.0, 0.0);
      f.u.set_frequency.frequency_mhz = static_cast<uint16_t>(mhz);
      f.u.set_frequency.ramp_ms = static_cast<uint16_t>(ms);
      const bw::Reply r = c.handle_command(f, static_cast<uint32_t>(t));
      if (!r.ack) std::printf("nack\n");
    } else if (word == "at" && std::cin >> t) {
      std::printf("%.6f\n", static_cast<double>(c.setpoint_hz(static_cast<uint32_t>(t))));
    } else {
      return 2;
    }
  }
  return 0;
}

// One line of the controller's state: what test_firmware_vs_python.py compares.
void print_state(const char* what, uint32_t t, bw::Controller& c, const bw::CrankTracker& k) {
  const bw::Frame s = c.status_frame(t, k);
  const bw::Status& st = s.u.status;
  // The duty when disabled or in duty mode; the speed loop's (frequency mode) is not compared.
  const bool duty_compared = !c.enabled() || c.mode() == bw::Controller::kModeDuty;
  std::printf("%s %lu %d %d %u %.6f %d %d %u %d %lu %u %d\n", what, static_cast<unsigned long>(t),
              c.enabled() ? 1 : 0, c.mode() == bw::Controller::kModeDuty ? 1 : 0,
              st.frequency_cmd_mhz, static_cast<double>(c.setpoint_hz(t)),
              (st.flags & bw::kFlagRamping) ? 1 : 0, c.watchdog_tripped() ? 1 : 0,
              c.watchdog_trips(), (st.flags & bw::kFlagInvalidCommand) ? 1 : 0,
              static_cast<unsigned long>(c.rx_errors()), c.sample_rate_hz(),
              duty_compared ? c.duty_permille() : 0);
}

void print_reply(uint32_t t, const bw::Reply& r, bw::Controller& c, const bw::CrankTracker& k) {
  // The order batwing_fw.ino's send_reply sends them in.
  if (r.ack) std::printf("ack %u %u\n", r.ack_frame.cmd_seq, r.ack_frame.cmd_type);
  if (r.nack) {
    std::printf("nack %u %u %u\n", r.nack_frame.cmd_seq, r.nack_frame.cmd_type,
                r.nack_frame.error);
  }
  if (r.hello) std::printf("hello %u\n", c.sample_rate_hz());
  if (r.status) print_state("status", t, c, k);
}

// stdin: "rx <t_us> <wire hex>" (bytes arriving at t: decoded and handled as batwing_fw.ino's
// loop does, with kAcceptCommands) or "tick <t_us>" (Controller::tick, no crank pulses).
// stdout: the replies of each rx and the state after each tick (print_state).
int script_lines() {
  bw::Controller c;
  bw::CrankTracker crank;
  bw::StreamDecoder rx(bw::kAcceptCommands);
  std::string word, hex;
  unsigned long long t = 0;
  while (std::cin >> word) {
    if (word == "rx" && std::cin >> t >> hex) {
      const uint32_t now = static_cast<uint32_t>(t);
      for (uint8_t b : unhex(hex)) {
        const bw::StreamDecoder::Result r = rx.feed(b);
        if (r == bw::StreamDecoder::kFrame) {
          print_reply(now, c.handle_command(rx.frame(), now), c, crank);
        } else if (r == bw::StreamDecoder::kError) {
          print_reply(now, c.handle_bad_frame(rx.last_status(), rx.raw(),
                                              static_cast<unsigned>(rx.raw_length()), now),
                      c, crank);
        }
      }
    } else if (word == "tick" && std::cin >> t) {
      const uint32_t now = static_cast<uint32_t>(t);
      const bw::Reply r = c.tick(now, crank);
      print_state(r.status ? "tick!" : "tick", now, c, crank);
    } else {
      return 2;
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 2 && std::string(argv[1]) == "--decode") return decode_lines();
  if (argc == 2 && std::string(argv[1]) == "--ramp") return ramp_lines();
  if (argc == 2 && std::string(argv[1]) == "--script") return script_lines();
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s <frames.json> | --decode\n", argv[0]);
    return 2;
  }
  try {
    return run_all(argv[1]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 2;
  }
}
