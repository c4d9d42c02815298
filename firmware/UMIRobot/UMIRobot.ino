// UMIRobot.ino - firmware for the UMIRobot's Arduino UNO (umirobot-edu).
//
// Wire-compatible with the original UMIRobot 22.4.x firmware at 115200 baud:
// the board prints one status line per loop
//   "6 q0 q1 q2 q3 q4 q5 6 p0 p1 p2 p3 p4 p5 5 d0 d1 d2 d3 d4 UMI\r\n"
// and accepts target lines "qd0 qd1 qd2 qd3 qd4 qd5\n" (integer degrees).
// What it does better than the original is listed in firmware/README.md.
//
// Pins: servos 3, 5, 6, 9, 10, 11 (index 5 is the gripper); potentiometers
// A0..A5; digital inputs 2, 4, 7, 8, 12 with pull-ups (1 = open).

#include "umirobot_core.h"
#include "servo_pulses.h"

static const uint8_t kServoPins[umirobot::kServoCount] = {3, 5, 6, 9, 10, 11};
static const uint8_t kPotPins[umirobot::kPotCount] = {A0, A1, A2, A3, A4, A5};
static const uint8_t kDigitalPins[umirobot::kDigitalCount] = {2, 4, 7, 8, 12};

static const unsigned long kBaud = 115200;
static const unsigned long kLoopDelayMs = 10;
// Bytes parsed per loop at most: more than one loop's worth at 115200 baud
// (~115 bytes in 10 ms), so the receive buffer never backs up, yet bounded.
static const uint8_t kMaxBytesPerLoop = 160;

static umirobot::CommandParser parser;
static umirobot::Slew slew;

void setup() {
  Serial.begin(kBaud);
  for (uint8_t i = 0; i < umirobot::kDigitalCount; ++i) pinMode(kDigitalPins[i], INPUT_PULLUP);
  servo_pulses::begin(kServoPins);
}

void loop() {
  // 1. Servos: move at most one degree toward the targets.
  slew.step();
  const int16_t* angles = slew.angles();
  for (uint8_t i = 0; i < umirobot::kServoCount; ++i) {
    servo_pulses::set_width_us(i, umirobot::pulse_width_us(angles[i]));
  }

  // 2. Inputs.
  uint16_t pots[umirobot::kPotCount];
  uint8_t digital[umirobot::kDigitalCount];
  for (uint8_t i = 0; i < umirobot::kPotCount; ++i) pots[i] = analogRead(kPotPins[i]);
  for (uint8_t i = 0; i < umirobot::kDigitalCount; ++i) digital[i] = digitalRead(kDigitalPins[i]) == HIGH;

  // 3. Commands: whatever bytes have arrived, without waiting for more.
  int16_t targets[umirobot::kServoCount];
  for (uint8_t n = 0; n < kMaxBytesPerLoop && Serial.available() > 0; ++n) {
    if (parser.feed(static_cast<uint8_t>(Serial.read()), targets)) slew.set_targets(targets);
  }

  // 4. One status line (the angles the servos are being driven to now).
  char line[umirobot::kStatusCapacity];
  const size_t length = umirobot::format_status(line, sizeof line, angles, pots, digital);
  Serial.write(reinterpret_cast<const uint8_t*>(line), length);

  delay(kLoopDelayMs);
}
