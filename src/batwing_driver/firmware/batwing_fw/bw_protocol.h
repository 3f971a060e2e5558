// The batwing serial protocol, version 1 (src/batwing_driver/PROTOCOL.md): frame structs in wire
// units, encode to COBS + 0x00 wire bytes, decode with the same checks in the same order as the
// Python codec (batwing_driver/protocol.py). Both are tested against test/vectors/frames.json.
// No Arduino.h, no heap, no STL: the same code runs on the Uno and in the host tests.
#ifndef BATWING_FW_BW_PROTOCOL_H
#define BATWING_FW_BW_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace bw {

const uint8_t kProtocolVersion = 1;
const size_t kMaxRawFrame = 64;                   // version + type + payload + CRC [bytes]
const size_t kMaxEncodedFrame = kMaxRawFrame + 1;  // between delimiters
const size_t kMaxWireFrame = kMaxEncodedFrame + 1;  // with the delimiter
const size_t kFirmwareVersionLen = 16;
const uint16_t kPhaseNone = 0xFFFF;

enum FrameType {
  kSetFrequency = 0x01,
  kSetEnable = 0x02,
  kHeartbeat = 0x03,
  kIdentify = 0x04,
  kSetDuty = 0x05,
  kSetSampleRate = 0x06,
  kHello = 0x81,
  kSample = 0x82,
  kStatus = 0x83,
  kAck = 0x84,
  kNack = 0x85,
};

enum ErrorCode {
  kErrBadCrc = 1,  // reserved, never sent by firmware 1.x
  kErrUnknownType = 2,
  kErrBadLength = 3,
  kErrOutOfRange = 4,
  kErrNotEnabled = 5,
  kErrBusy = 6,  // reserved
  kErrBadVersion = 7,
};

// Receiver checks, in the order they are made (PROTOCOL.md "Receiver checks").
enum DecodeStatus {
  kDecodeOk = 0,
  kDecodeOversize,
  kDecodeCobs,
  kDecodeTruncated,
  kDecodeCrc,
  kDecodeVersion,
  kDecodeType,
  kDecodeLength,
  kDecodeField,
};

// The reason names used by the Python codec and the vectors ("crc", "length", ...).
const char* decode_status_name(DecodeStatus s);

// Status.state bits and Status.flags bits.
const uint8_t kStateEnabled = 0x01;
const uint8_t kStateWatchdogTripped = 0x02;
const uint16_t kFlagCrankSensed = 0x0001;
const uint16_t kFlagClosedLoop = 0x0002;
const uint16_t kFlagDutyMode = 0x0004;
const uint16_t kFlagRamping = 0x0008;
const uint16_t kFlagSampleOverrun = 0x0010;
const uint16_t kFlagInvalidCommand = 0x0020;

struct Hello {
  uint32_t device_time_us;
  uint16_t sample_rate_hz;
  uint8_t protocol_version;
  char firmware_version[kFirmwareVersionLen + 1];  // NUL-terminated here, NUL-padded on the wire
};
struct Sample {
  uint32_t seq;
  uint32_t device_time_us;
  uint16_t adc_up;
  uint16_t adc_down;
  int16_t duty_permille;
  uint16_t phase;  // crank angle * 65535 / (2 pi); kPhaseNone if not sensed
};
struct Status {
  uint32_t device_time_us;
  uint8_t state;
  uint16_t flags;
  uint16_t frequency_cmd_mhz;
  uint16_t frequency_meas_mhz;
  uint16_t frequency_setpoint_mhz;
  int16_t duty_permille;
  uint16_t watchdog_trips;
  uint32_t rx_errors;
};
struct Ack {
  uint16_t cmd_seq;
  uint8_t cmd_type;
};
struct Nack {
  uint16_t cmd_seq;
  uint8_t cmd_type;
  uint8_t error;
};
struct SetFrequency {
  uint16_t cmd_seq;
  uint16_t frequency_mhz;
  uint16_t ramp_ms;
};
struct SetEnable {
  uint16_t cmd_seq;
  uint8_t enable;
};
struct SeqOnly {  // Heartbeat, Identify
  uint16_t cmd_seq;
};
struct SetDuty {
  uint16_t cmd_seq;
  int16_t duty_permille;
};
struct SetSampleRate {
  uint16_t cmd_seq;
  uint16_t sample_rate_hz;
};

struct Frame {
  uint8_t type;  // FrameType
  union {
    Hello hello;
    Sample sample;
    Status status;
    Ack ack;
    Nack nack;
    SetFrequency set_frequency;
    SetEnable set_enable;
    SeqOnly heartbeat;
    SeqOnly identify;
    SetDuty set_duty;
    SetSampleRate set_sample_rate;
  } u;
};

// Payload length of a type, or -1 if the type is unknown.
int payload_length(uint8_t type);
inline bool is_command_type(uint8_t type) { return type >= 0x01 && type <= 0x06; }

// Unstuffed frame (version, type, payload, CRC little-endian) into raw (capacity cap).
// Returns its length, 0 if the type is unknown or cap is too small.
size_t encode_raw(const Frame& f, uint8_t* raw, size_t cap);
// Wire bytes: COBS(raw) + 0x00 into out (capacity cap, kMaxWireFrame is always enough).
// Returns the length including the delimiter, 0 on failure.
size_t encode(const Frame& f, uint8_t* out, size_t cap);

enum Accept { kAcceptAll = 0, kAcceptCommands = 1 };
// Decodes one unstuffed frame. With kAcceptCommands (the device) a device-to-host type is
// kDecodeType. Field checks (kDecodeField) follow the Python codec.
DecodeStatus decode_raw(const uint8_t* raw, size_t n, Frame* out, Accept accept = kAcceptAll);
// Decodes one COBS frame without its delimiter (decodes into a local buffer).
DecodeStatus decode_encoded(const uint8_t* enc, size_t n, Frame* out,
                            Accept accept = kAcceptAll);

// The NACK a device sends for a frame that failed decode_raw with status s (raw: the unstuffed
// bytes, n their count). Returns false for checks 1-4 (oversize, COBS, truncated, CRC): no reply.
bool nack_for(DecodeStatus s, const uint8_t* raw, size_t n, Nack* out);

// Incremental byte-at-a-time decoder with the Python Decoder's counters and semantics.
class StreamDecoder {
 public:
  enum Result { kNone = 0, kFrame, kError };
  explicit StreamDecoder(Accept accept = kAcceptAll);
  // Feeds one byte. kFrame: frame() holds a decoded frame. kError: last_status() says why and
  // raw()/raw_length() hold the unstuffed bytes when they could be unstuffed (for a NACK).
  Result feed(uint8_t byte);
  void reset();  // drop a partial frame; counters kept

  const Frame& frame() const { return frame_; }
  DecodeStatus last_status() const { return status_; }
  const uint8_t* raw() const { return buf_; }
  size_t raw_length() const { return raw_len_; }

  uint32_t frames_ok;
  uint32_t crc_errors;
  uint32_t framing_errors;
  uint32_t bytes_discarded;

 private:
  Accept accept_;
  uint8_t buf_[kMaxEncodedFrame];
  size_t len_;
  size_t raw_len_;
  bool discarding_;
  DecodeStatus status_;
  Frame frame_;
};

}  // namespace bw

#endif  // BATWING_FW_BW_PROTOCOL_H
