// The device's fixed facts (firmware 1.x): the one home of each. Everything else derives from
// these lines: ControllerConfig's defaults and batwing_fw.ino here; on the host the Python
// mirror batwing_common/limits.py, which test/test_device_facts.py checks against this file
// (it parses the `#define` and `const` lines below: one constant per line, a plain number each).
#ifndef BATWING_FW_BW_CONFIG_H
#define BATWING_FW_BW_CONFIG_H

#include <stdint.h>

#define BW_BAUD_DEFAULT 500000UL  // UART baud of the flashed image (PROTOCOL.md "Link")
#ifndef BW_BAUD  // a variant: BW_EXTRA_CPPFLAGS=-DBW_BAUD=1000000UL (the simavr 2 kHz test)
#define BW_BAUD BW_BAUD_DEFAULT
#endif

namespace bw {

const uint32_t kWatchdogUs = 300000UL;         // no valid command this long: motors stop
const float kMaxFrequencyHz = 6.0f;            // SetFrequency above it: NACK OUT_OF_RANGE
const float kMaxDuty = 1.0f;                   // |duty| limit of SetDuty and the speed loop
const uint16_t kDefaultSampleRateHz = 500;     // sample rate after a reset
const uint16_t kMinSampleRateHz = 10;          // SetSampleRate range (PROTOCOL.md budget)
const uint16_t kMaxSampleRateHz = 2000;        // the most 500 kbaud, ADC and CPU hold
const uint32_t kStatusPeriodUs = 100000UL;     // periodic STATUS (10 Hz)
const uint32_t kTickUs = 2000UL;               // controller period (ramp, watchdog, loop)

}  // namespace bw

#endif  // BATWING_FW_BW_CONFIG_H
