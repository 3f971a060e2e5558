#include "bw_protocol.h"

#include <string.h>

#include "bw_cobs.h"
#include "bw_crc16.h"

namespace bw {

namespace {

inline void put_u16(uint8_t*& p, uint16_t v) {
  *p++ = static_cast<uint8_t>(v & 0xFF);
  *p++ = static_cast<uint8_t>(v >> 8);
}
inline void put_u32(uint8_t*& p, uint32_t v) {
  put_u16(p, static_cast<uint16_t>(v & 0xFFFF));
  put_u16(p, static_cast<uint16_t>(v >> 16));
}
inline uint16_t get_u16(const uint8_t*& p) {
  const uint16_t v = static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
  p += 2;
  return v;
}
inline uint32_t get_u32(const uint8_t*& p) {
  const uint32_t lo = get_u16(p);
  const uint32_t hi = get_u16(p);
  return lo | (hi << 16);
}
inline bool duty_ok(int16_t d) { return d >= -1000 && d <= 1000; }

}  // namespace

const char* decode_status_name(DecodeStatus s) {
  switch (s) {
    case kDecodeOk: return "ok";
    case kDecodeOversize: return "oversize";
    case kDecodeCobs: return "cobs";
    case kDecodeTruncated: return "truncated";
    case kDecodeCrc: return "crc";
    case kDecodeVersion: return "version";
    case kDecodeType: return "type";
    case kDecodeLength: return "length";
    case kDecodeField: return "field";
  }
  return "?";
}

int payload_length(uint8_t type) {
  switch (type) {
    case kSetFrequency: return 6;
    case kSetEnable: return 3;
    case kHeartbeat: return 2;
    case kIdentify: return 2;
    case kSetDuty: return 4;
    case kSetSampleRate: return 4;
    case kHello: return 7 + static_cast<int>(kFirmwareVersionLen);
    case kSample: return 16;
    case kStatus: return 21;
    case kAck: return 3;
    case kNack: return 4;
    default: return -1;
  }
}

size_t encode_raw(const Frame& f, uint8_t* raw, size_t cap) {
  const int plen = payload_length(f.type);
  if (plen < 0 || cap < static_cast<size_t>(plen) + 4) return 0;
  uint8_t* p = raw;
  *p++ = kProtocolVersion;
  *p++ = f.type;
  switch (f.type) {
    case kHello: {
      put_u32(p, f.u.hello.device_time_us);
      put_u16(p, f.u.hello.sample_rate_hz);
      *p++ = f.u.hello.protocol_version;
      const size_t n = strnlen(f.u.hello.firmware_version, kFirmwareVersionLen);
      memcpy(p, f.u.hello.firmware_version, n);
      memset(p + n, 0, kFirmwareVersionLen - n);
      p += kFirmwareVersionLen;
      break;
    }
    case kSample:
      put_u32(p, f.u.sample.seq);
      put_u32(p, f.u.sample.device_time_us);
      put_u16(p, f.u.sample.adc_up);
      put_u16(p, f.u.sample.adc_down);
      put_u16(p, static_cast<uint16_t>(f.u.sample.duty_permille));
      put_u16(p, f.u.sample.phase);
      break;
    case kStatus:
      put_u32(p, f.u.status.device_time_us);
      *p++ = f.u.status.state;
      put_u16(p, f.u.status.flags);
      put_u16(p, f.u.status.frequency_cmd_mhz);
      put_u16(p, f.u.status.frequency_meas_mhz);
      put_u16(p, f.u.status.frequency_setpoint_mhz);
      put_u16(p, static_cast<uint16_t>(f.u.status.duty_permille));
      put_u16(p, f.u.status.watchdog_trips);
      put_u32(p, f.u.status.rx_errors);
      break;
    case kAck:
      put_u16(p, f.u.ack.cmd_seq);
      *p++ = f.u.ack.cmd_type;
      break;
    case kNack:
      put_u16(p, f.u.nack.cmd_seq);
      *p++ = f.u.nack.cmd_type;
      *p++ = f.u.nack.error;
      break;
    case kSetFrequency:
      put_u16(p, f.u.set_frequency.cmd_seq);
      put_u16(p, f.u.set_frequency.frequency_mhz);
      put_u16(p, f.u.set_frequency.ramp_ms);
      break;
    case kSetEnable:
      put_u16(p, f.u.set_enable.cmd_seq);
      *p++ = f.u.set_enable.enable;
      break;
    case kHeartbeat:
      put_u16(p, f.u.heartbeat.cmd_seq);
      break;
    case kIdentify:
      put_u16(p, f.u.identify.cmd_seq);
      break;
    case kSetDuty:
      put_u16(p, f.u.set_duty.cmd_seq);
      put_u16(p, static_cast<uint16_t>(f.u.set_duty.duty_permille));
      break;
    case kSetSampleRate:
      put_u16(p, f.u.set_sample_rate.cmd_seq);
      put_u16(p, f.u.set_sample_rate.sample_rate_hz);
      break;
    default:
      return 0;
  }
  const uint16_t crc = crc16(raw, static_cast<size_t>(p - raw));
  put_u16(p, crc);
  return static_cast<size_t>(p - raw);
}

size_t encode(const Frame& f, uint8_t* out, size_t cap) {
  uint8_t raw[kMaxRawFrame];
  const size_t n = encode_raw(f, raw, sizeof raw);
  if (n == 0 || cap < 1) return 0;
  const size_t m = cobs_encode(raw, n, out, cap - 1);
  if (m == 0) return 0;
  out[m] = 0;
  return m + 1;
}

DecodeStatus decode_raw(const uint8_t* raw, size_t n, Frame* out, Accept accept) {
  if (n > kMaxRawFrame) return kDecodeOversize;
  if (n < 4) return kDecodeTruncated;
  const uint16_t crc = crc16(raw, n - 2);
  const uint16_t got = static_cast<uint16_t>(raw[n - 2] | (raw[n - 1] << 8));
  if (crc != got) return kDecodeCrc;
  if (raw[0] != kProtocolVersion) return kDecodeVersion;
  const uint8_t type = raw[1];
  const int plen = payload_length(type);
  if (plen < 0 || (accept == kAcceptCommands && !is_command_type(type))) return kDecodeType;
  if (n != static_cast<size_t>(plen) + 4) return kDecodeLength;
  const uint8_t* p = raw + 2;
  Frame f;
  memset(&f, 0, sizeof f);
  f.type = type;
  switch (type) {
    case kHello: {
      f.u.hello.device_time_us = get_u32(p);
      f.u.hello.sample_rate_hz = get_u16(p);
      f.u.hello.protocol_version = *p++;
      // NUL padding only at the end; printable ASCII before it (the Python codec: ASCII).
      size_t len = kFirmwareVersionLen;
      while (len > 0 && p[len - 1] == 0) --len;
      for (size_t i = 0; i < len; ++i) {
        if (p[i] == 0 || p[i] > 0x7F) return kDecodeField;
      }
      memcpy(f.u.hello.firmware_version, p, len);
      f.u.hello.firmware_version[len] = 0;
      break;
    }
    case kSample:
      f.u.sample.seq = get_u32(p);
      f.u.sample.device_time_us = get_u32(p);
      f.u.sample.adc_up = get_u16(p);
      f.u.sample.adc_down = get_u16(p);
      f.u.sample.duty_permille = static_cast<int16_t>(get_u16(p));
      f.u.sample.phase = get_u16(p);
      if (f.u.sample.adc_up > 1023 || f.u.sample.adc_down > 1023 ||
          !duty_ok(f.u.sample.duty_permille)) {
        return kDecodeField;
      }
      break;
    case kStatus:
      f.u.status.device_time_us = get_u32(p);
      f.u.status.state = *p++;
      f.u.status.flags = get_u16(p);
      f.u.status.frequency_cmd_mhz = get_u16(p);
      f.u.status.frequency_meas_mhz = get_u16(p);
      f.u.status.frequency_setpoint_mhz = get_u16(p);
      f.u.status.duty_permille = static_cast<int16_t>(get_u16(p));
      f.u.status.watchdog_trips = get_u16(p);
      f.u.status.rx_errors = get_u32(p);
      if ((f.u.status.state & ~0x03) != 0 || !duty_ok(f.u.status.duty_permille)) {
        return kDecodeField;
      }
      break;
    case kAck:
      f.u.ack.cmd_seq = get_u16(p);
      f.u.ack.cmd_type = *p++;
      break;
    case kNack:
      f.u.nack.cmd_seq = get_u16(p);
      f.u.nack.cmd_type = *p++;
      f.u.nack.error = *p++;
      if (f.u.nack.error < kErrBadCrc || f.u.nack.error > kErrBadVersion) return kDecodeField;
      break;
    case kSetFrequency:
      f.u.set_frequency.cmd_seq = get_u16(p);
      f.u.set_frequency.frequency_mhz = get_u16(p);
      f.u.set_frequency.ramp_ms = get_u16(p);
      break;
    case kSetEnable:
      f.u.set_enable.cmd_seq = get_u16(p);
      f.u.set_enable.enable = *p++;
      if (f.u.set_enable.enable > 1) return kDecodeField;
      break;
    case kHeartbeat:
      f.u.heartbeat.cmd_seq = get_u16(p);
      break;
    case kIdentify:
      f.u.identify.cmd_seq = get_u16(p);
      break;
    case kSetDuty:
      f.u.set_duty.cmd_seq = get_u16(p);
      f.u.set_duty.duty_permille = static_cast<int16_t>(get_u16(p));
      if (!duty_ok(f.u.set_duty.duty_permille)) return kDecodeField;
      break;
    case kSetSampleRate:
      f.u.set_sample_rate.cmd_seq = get_u16(p);
      f.u.set_sample_rate.sample_rate_hz = get_u16(p);
      break;
    default:
      return kDecodeType;
  }
  *out = f;
  return kDecodeOk;
}

DecodeStatus decode_encoded(const uint8_t* enc, size_t n, Frame* out, Accept accept) {
  if (n > kMaxEncodedFrame) return kDecodeOversize;
  uint8_t raw[kMaxEncodedFrame];
  const long m = cobs_decode(enc, n, raw, sizeof raw);
  if (m < 0) return kDecodeCobs;
  return decode_raw(raw, static_cast<size_t>(m), out, accept);
}

bool nack_for(DecodeStatus s, const uint8_t* raw, size_t n, Nack* out) {
  uint8_t error;
  switch (s) {
    case kDecodeVersion: error = kErrBadVersion; break;
    case kDecodeType: error = kErrUnknownType; break;
    case kDecodeLength: error = kErrBadLength; break;
    case kDecodeField: error = kErrOutOfRange; break;
    default: return false;  // untrusted frame (or ok): no reply
  }
  // The frame passed its CRC, so n >= 4; the cmd_seq is there if the payload has 2 bytes.
  out->cmd_type = raw[1];
  out->cmd_seq = n >= 6 ? static_cast<uint16_t>(raw[2] | (raw[3] << 8)) : 0;
  out->error = error;
  return true;
}

StreamDecoder::StreamDecoder(Accept accept)
    : frames_ok(0), crc_errors(0), framing_errors(0), bytes_discarded(0), accept_(accept),
      len_(0), raw_len_(0), discarding_(false), status_(kDecodeOk) {
  memset(&frame_, 0, sizeof frame_);
}

void StreamDecoder::reset() {
  len_ = 0;
  discarding_ = false;
}

StreamDecoder::Result StreamDecoder::feed(uint8_t byte) {
  if (byte != 0) {
    if (discarding_) {
      ++bytes_discarded;
      return kNone;
    }
    if (len_ == kMaxEncodedFrame) {  // one byte too many: oversize, drop until the delimiter
      ++framing_errors;
      bytes_discarded += static_cast<uint32_t>(len_) + 1;
      len_ = 0;
      raw_len_ = 0;
      discarding_ = true;
      status_ = kDecodeOversize;
      return kError;
    }
    buf_[len_++] = byte;
    return kNone;
  }
  // Delimiter.
  if (discarding_) {
    discarding_ = false;
    return kNone;
  }
  const size_t n = len_;
  len_ = 0;
  if (n == 0) return kNone;  // empty frame: ignored
  raw_len_ = 0;
  const long m = cobs_decode(buf_, n, buf_, sizeof buf_);  // in place
  if (m < 0) {
    status_ = kDecodeCobs;
  } else {
    raw_len_ = static_cast<size_t>(m);
    status_ = decode_raw(buf_, raw_len_, &frame_, accept_);
  }
  if (status_ == kDecodeOk) {
    ++frames_ok;
    return kFrame;
  }
  bytes_discarded += static_cast<uint32_t>(n);
  if (status_ == kDecodeCrc) {
    ++crc_errors;
  } else {
    ++framing_errors;
  }
  return kError;
}

}  // namespace bw
