// umirobot_core.h - the portable heart of the UMIRobot firmware.
//
// Everything here is plain C++ (no Arduino, no AVR registers), so the same
// code runs in the sketch and in the host unit tests and fuzzer
// (firmware/host_tests/). The sketch only glues it to Serial, analogRead,
// digitalRead and the servo pulse generator.
//
// Wire protocol (compatible with the original UMIRobot 22.4.x firmware):
//   host -> board  "qd0 qd1 qd2 qd3 qd4 qd5\n"  six signed integer degrees
//   board -> host  "6 q0 .. q5 6 p0 .. p5 5 d0 .. d4 UMI\r\n", every value
//                  followed by one space.
#ifndef UMIROBOT_CORE_H
#define UMIROBOT_CORE_H

#include <stddef.h>
#include <stdint.h>

namespace umirobot {

const uint8_t kServoCount = 6;    // five joints plus the gripper
const uint8_t kPotCount = 6;      // potentiometers on A0..A5
const uint8_t kDigitalCount = 5;  // digital inputs with pull-ups
const int16_t kLimitDeg = 90;     // every servo command is clamped to +/-90

// Longest command line we keep (bytes before the LF). A valid command with
// single spaces is at most 23 bytes ("-90 -90 -90 -90 -90 -90"); the slack
// allows extra blanks. Longer lines are dropped whole.
const uint8_t kMaxCommandLength = 48;
// Largest digit count accepted for one number (keeps the arithmetic far
// from overflow; "00090" is still 90, "123456" is malformed).
const uint8_t kMaxDigits = 5;

// Longest status line: 2 + 6*4 + 2 + 6*5 + 2 + 5*2 + 5 = 75 bytes.
const uint8_t kStatusCapacity = 80;

// Servo pulse range of the original (Servo.h defaults): angle 0 -> 544 us,
// angle 180 -> 2400 us, and command c degrees -> angle c + 90.
const uint16_t kPulseMinUs = 544;
const uint16_t kPulseMaxUs = 2400;

// Clamp any integer to [-kLimitDeg, kLimitDeg].
int16_t clamp_degrees(int32_t degrees);

// Pulse width for a servo command in microseconds:
//   w = 544 + (2400 - 544) * (c + 90) / 180, rounded to the nearest us,
// after clamping c to +/-90.
uint16_t pulse_width_us(int16_t degrees);

// Assembles command lines byte by byte; never blocks, never allocates.
//
// A line is accepted when it holds exactly six integers (optional sign, at
// most kMaxDigits digits) separated by blanks (spaces or tabs), ends in LF
// or CRLF and is at most kMaxCommandLength bytes long. Anything else (a
// float, five or seven numbers, letters, an over-long line) is dropped
// whole, and the next line starts clean. Empty lines are ignored.
class CommandParser {
 public:
  CommandParser();

  // Feed one received byte. Returns true when this byte completed a valid
  // command; the six clamped targets are then written to `targets`
  // (untouched otherwise).
  bool feed(uint8_t byte, int16_t targets[kServoCount]);

  // Forget a partially received line.
  void reset();

  // Lines dropped as malformed since construction (diagnostics, tests).
  uint16_t dropped_lines() const { return dropped_; }

 private:
  bool parse_line(int16_t targets[kServoCount]) const;

  char line_[kMaxCommandLength];
  uint8_t length_;
  bool overflowed_;
  uint16_t dropped_;
};

// The commanded servo angles move toward their targets by at most one
// degree per step() (one step per firmware loop).
class Slew {
 public:
  Slew();
  void set_targets(const int16_t targets[kServoCount]);
  void step();
  const int16_t* angles() const { return angles_; }
  const int16_t* targets() const { return targets_; }

 private:
  int16_t angles_[kServoCount];
  int16_t targets_[kServoCount];
};

// Write one status line into `out` (no terminating NUL is needed by the
// caller, but one is written when there is room). Returns the number of
// bytes of the line, or 0 when `capacity` is too small.
// Potentiometer counts above 1023 are clamped; digital values print as 0/1.
size_t format_status(char* out, size_t capacity,
                     const int16_t angles[kServoCount],
                     const uint16_t pots[kPotCount],
                     const uint8_t digital[kDigitalCount]);

}  // namespace umirobot

#endif  // UMIROBOT_CORE_H
