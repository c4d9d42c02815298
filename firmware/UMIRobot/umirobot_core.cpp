// umirobot_core.cpp - parsing, clamping, slewing and status formatting.
// Portable C++ (C++98 subset): compiled by avr-g++ in the sketch and by g++
// in the host tests. See umirobot_core.h for the contract.
#include "umirobot_core.h"

namespace umirobot {

int16_t clamp_degrees(int32_t degrees) {
  if (degrees > kLimitDeg) return kLimitDeg;
  if (degrees < -kLimitDeg) return -kLimitDeg;
  return static_cast<int16_t>(degrees);
}

uint16_t pulse_width_us(int16_t degrees) {
  const int32_t angle = static_cast<int32_t>(clamp_degrees(degrees)) + kLimitDeg;  // 0..180
  const int32_t span = kPulseMaxUs - kPulseMinUs;
  // + 90 rounds the division by 180 to the nearest microsecond.
  return static_cast<uint16_t>(kPulseMinUs + (span * angle + 90) / 180);
}

// ---------------------------------------------------------------- parser --

CommandParser::CommandParser() : length_(0), overflowed_(false), dropped_(0) {}

void CommandParser::reset() {
  length_ = 0;
  overflowed_ = false;
}

bool CommandParser::feed(uint8_t byte, int16_t targets[kServoCount]) {
  if (byte != '\n') {
    if (overflowed_) return false;  // skip the rest of an over-long line
    if (length_ >= kMaxCommandLength) {
      overflowed_ = true;
      return false;
    }
    line_[length_++] = static_cast<char>(byte);
    return false;
  }
  // End of line.
  const bool overflowed = overflowed_;
  bool accepted = false;
  if (overflowed) {
    ++dropped_;
  } else if (length_ > 0 && !(length_ == 1 && line_[0] == '\r')) {
    accepted = parse_line(targets);
    if (!accepted) ++dropped_;
  }
  reset();
  return accepted;
}

static bool is_blank(char c) { return c == ' ' || c == '\t'; }

bool CommandParser::parse_line(int16_t targets[kServoCount]) const {
  uint8_t end = length_;
  if (end > 0 && line_[end - 1] == '\r') --end;  // CRLF line ending

  int16_t values[kServoCount];
  uint8_t count = 0;
  uint8_t i = 0;
  for (;;) {
    while (i < end && is_blank(line_[i])) ++i;
    if (i == end) break;
    if (count == kServoCount) return false;  // a seventh number (or junk)

    bool negative = false;
    if (line_[i] == '+' || line_[i] == '-') {
      negative = line_[i] == '-';
      ++i;
    }
    int32_t magnitude = 0;
    uint8_t digits = 0;
    while (i < end && line_[i] >= '0' && line_[i] <= '9') {
      if (++digits > kMaxDigits) return false;
      magnitude = magnitude * 10 + (line_[i] - '0');
      ++i;
    }
    if (digits == 0) return false;                   // "-", "x", "."
    if (i < end && !is_blank(line_[i])) return false;  // "1.5", "3x", "1\r2"
    values[count++] = clamp_degrees(negative ? -magnitude : magnitude);
  }
  if (count != kServoCount) return false;
  for (uint8_t k = 0; k < kServoCount; ++k) targets[k] = values[k];
  return true;
}

// ------------------------------------------------------------------ slew --

Slew::Slew() {
  for (uint8_t i = 0; i < kServoCount; ++i) {
    angles_[i] = 0;
    targets_[i] = 0;
  }
}

void Slew::set_targets(const int16_t targets[kServoCount]) {
  for (uint8_t i = 0; i < kServoCount; ++i) targets_[i] = clamp_degrees(targets[i]);
}

void Slew::step() {
  for (uint8_t i = 0; i < kServoCount; ++i) {
    if (angles_[i] < targets_[i]) {
      ++angles_[i];
    } else if (angles_[i] > targets_[i]) {
      --angles_[i];
    }
  }
}

// ---------------------------------------------------------------- status --

namespace {

// Appends text to a bounded buffer; remembers if it ever ran out of room.
struct Writer {
  char* out;
  size_t capacity;
  size_t length;
  bool full;

  void put(char c) {
    if (length < capacity) {
      out[length++] = c;
    } else {
      full = true;
    }
  }
  // A signed integer followed by one space. Digits come from subtracting
  // powers of ten: the AVR has no divide instruction, and a 32-bit division
  // per digit made the status line cost ~1.5 ms per loop.
  void number(int16_t value) {
    uint16_t magnitude;
    if (value < 0) {
      put('-');
      magnitude = static_cast<uint16_t>(-static_cast<int32_t>(value));
    } else {
      magnitude = static_cast<uint16_t>(value);
    }
    static const uint16_t kPowers[4] = {10000u, 1000u, 100u, 10u};
    bool started = false;
    for (uint8_t k = 0; k < 4; ++k) {
      char digit = '0';
      while (magnitude >= kPowers[k]) {
        magnitude = static_cast<uint16_t>(magnitude - kPowers[k]);
        ++digit;
      }
      if (started || digit != '0') {
        put(digit);
        started = true;
      }
    }
    put(static_cast<char>('0' + magnitude));
    put(' ');
  }
};

}  // namespace

size_t format_status(char* out, size_t capacity,
                     const int16_t angles[kServoCount],
                     const uint16_t pots[kPotCount],
                     const uint8_t digital[kDigitalCount]) {
  Writer w = {out, capacity, 0, false};
  w.number(kServoCount);
  for (uint8_t i = 0; i < kServoCount; ++i) w.number(angles[i]);
  w.number(kPotCount);
  for (uint8_t i = 0; i < kPotCount; ++i) w.number(static_cast<int16_t>(pots[i] > 1023u ? 1023u : pots[i]));
  w.number(kDigitalCount);
  for (uint8_t i = 0; i < kDigitalCount; ++i) w.number(digital[i] ? 1 : 0);
  w.put('U');
  w.put('M');
  w.put('I');
  w.put('\r');
  w.put('\n');
  if (w.full) return 0;
  if (w.length < capacity) out[w.length] = '\0';
  return w.length;
}

}  // namespace umirobot
