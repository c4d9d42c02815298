// servo_pulses.cpp - see servo_pulses.h. AVR only: the host build of the
// portable core never compiles this file.
#if defined(__AVR__)

#include "servo_pulses.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "umirobot_core.h"

namespace servo_pulses {
namespace {

// 16 MHz / 8 = 2 MHz: two ticks per microsecond.
const uint16_t kTicksPerUs = F_CPU / 8000000UL;
const uint16_t kFrameTicks = 20000U * kTicksPerUs;  // 20 ms -> 50 Hz
// Every edge happens this long after its compare match (see the ISR).
const uint16_t kLeadTicks = 16 * kTicksPerUs;

volatile uint8_t* port_[kChannelCount];
uint8_t mask_[kChannelCount];
volatile uint16_t ticks_[kChannelCount];
// Interrupt state: which slot comes next and the ticks used in this frame.
volatile uint8_t slot_ = 0;
volatile uint16_t used_ticks_ = 0;

uint16_t clamp_width(uint16_t width_us) {
  if (width_us < umirobot::kPulseMinUs) return umirobot::kPulseMinUs;
  if (width_us > umirobot::kPulseMaxUs) return umirobot::kPulseMaxUs;
  return width_us;
}

}  // namespace

void begin(const uint8_t pins[kChannelCount]) {
  const uint16_t centre = clamp_width(umirobot::pulse_width_us(0));
  for (uint8_t i = 0; i < kChannelCount; ++i) {
    port_[i] = portOutputRegister(digitalPinToPort(pins[i]));
    mask_[i] = digitalPinToBitMask(pins[i]);
    ticks_[i] = centre * kTicksPerUs;
    digitalWrite(pins[i], LOW);
    pinMode(pins[i], OUTPUT);
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // The Arduino core left Timer1 in 8-bit PWM mode; take it over fully.
    TCCR1A = 0;
    TCCR1B = 0;
    TCNT1 = 0;
    OCR1A = 100 * kTicksPerUs;  // first pulse 100 us from now
    slot_ = 0;
    used_ticks_ = 0;
    TIFR1 = _BV(OCF1A);      // drop a stale compare flag
    TIMSK1 = _BV(OCIE1A);
    TCCR1B = _BV(WGM12) | _BV(CS11);  // CTC on OCR1A, clk/8
  }
}

void set_width_us(uint8_t channel, uint16_t width_us) {
  if (channel >= kChannelCount) return;
  const uint16_t ticks = clamp_width(width_us) * kTicksPerUs;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { ticks_[channel] = ticks; }  // 16-bit: not atomic otherwise
}

}  // namespace servo_pulses

using namespace servo_pulses;

// In CTC mode the counter restarts at 0 on each match, so every period is
// exactly OCR1A + 1 ticks. To make the pin edges just as exact, the handler
// waits until the counter reaches kLeadTicks before it switches the pins:
// whatever delayed the interrupt (another interrupt, a short cli section in
// the Arduino core) is absorbed, so each pulse lasts its ticks to within
// about half a microsecond. The wait costs at most ~16 us per edge.
ISR(TIMER1_COMPA_vect) {
  const uint8_t slot = slot_;
  volatile uint8_t* off_port = 0;
  uint8_t off_mask = 0;
  volatile uint8_t* on_port = 0;
  uint8_t on_mask = 0;
  uint16_t next;
  if (slot < kChannelCount) {
    if (slot > 0) {
      off_port = port_[slot - 1];
      off_mask = mask_[slot - 1];
    }
    on_port = port_[slot];
    on_mask = mask_[slot];
    next = ticks_[slot];
    used_ticks_ += next;
    slot_ = slot + 1;
  } else {
    off_port = port_[kChannelCount - 1];
    off_mask = mask_[kChannelCount - 1];
    next = kFrameTicks - used_ticks_;  // rest of the 20 ms frame (>= 5.6 ms)
    used_ticks_ = 0;
    slot_ = 0;
  }
  OCR1A = next - 1;
  while (TCNT1 < kLeadTicks) {
  }
  if (off_port) *off_port &= static_cast<uint8_t>(~off_mask);
  if (on_port) *on_port |= on_mask;
}

#endif  // __AVR__
