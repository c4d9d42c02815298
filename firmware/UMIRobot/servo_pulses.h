// servo_pulses.h - hobby-servo pulses on six pins from Timer1 (ATmega328P).
//
// One pulse after another on pins 3, 5, 6, 9, 10, 11, each 544..2400 us,
// then a pause that completes the 20 ms (50 Hz) frame. Timer1 runs in CTC
// mode at 2 MHz (0.5 us ticks); each compare-match interrupt ends the
// current pulse, starts the next one and loads its length. Replaces the
// Arduino Servo library (not packaged in Debian).
//
// Side effect: analogWrite() on pins 9 and 10 no longer works (Timer1 is
// taken), exactly as with the Servo library.
#ifndef UMIROBOT_SERVO_PULSES_H
#define UMIROBOT_SERVO_PULSES_H

#include <stdint.h>

namespace servo_pulses {

const uint8_t kChannelCount = 6;

// Make the six pins outputs, centre every servo (0 degrees, 1472 us) and
// start Timer1. Call once from setup(), after the Arduino core's init().
void begin(const uint8_t pins[kChannelCount]);

// Set channel `channel`'s pulse width in microseconds (clamped to
// 544..2400). Takes effect at that channel's next pulse.
void set_width_us(uint8_t channel, uint16_t width_us);

}  // namespace servo_pulses

#endif  // UMIROBOT_SERVO_PULSES_H
