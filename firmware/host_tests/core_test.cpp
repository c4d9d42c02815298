// Unit tests of the portable firmware core, built and run on the host by
// tests/test_firmware_core.py:  g++ -I../UMIRobot core_test.cpp umirobot_core.cpp
#include <stdio.h>
#include <string.h>

#include "umirobot_core.h"

using namespace umirobot;

static int checks = 0;
static int failures = 0;

#define CHECK(cond)                                                   \
  do {                                                                \
    ++checks;                                                         \
    if (!(cond)) {                                                    \
      ++failures;                                                     \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                 \
  } while (0)

// Feed a whole string; return how many lines were accepted, the last
// accepted targets in `out`.
static int feed_all(CommandParser& p, const char* bytes, size_t n, int16_t out[kServoCount]) {
  int accepted = 0;
  for (size_t i = 0; i < n; ++i) {
    if (p.feed(static_cast<uint8_t>(bytes[i]), out)) ++accepted;
  }
  return accepted;
}
static int feed_str(CommandParser& p, const char* s, int16_t out[kServoCount]) {
  return feed_all(p, s, strlen(s), out);
}

static bool targets_are(const int16_t t[kServoCount], int a, int b, int c, int d, int e, int f) {
  return t[0] == a && t[1] == b && t[2] == c && t[3] == d && t[4] == e && t[5] == f;
}

static void test_status_format() {
  const int16_t q[kServoCount] = {0, -90, 90, 1, -1, 45};
  const uint16_t p[kPotCount] = {0, 1023, 512, 1, 1000, 5000};
  const uint8_t d[kDigitalCount] = {1, 0, 1, 7, 0};
  char line[kStatusCapacity];
  size_t n = format_status(line, sizeof line, q, p, d);
  const char* expected = "6 0 -90 90 1 -1 45 6 0 1023 512 1 1000 1023 5 1 0 1 1 0 UMI\r\n";
  CHECK(n == strlen(expected));
  CHECK(memcmp(line, expected, strlen(expected)) == 0);

  // The longest possible line fits the documented capacity.
  const int16_t qmax[kServoCount] = {-90, -90, -90, -90, -90, -90};
  const uint16_t pmax[kPotCount] = {1023, 1023, 1023, 1023, 1023, 1023};
  n = format_status(line, sizeof line, qmax, pmax, d);
  CHECK(n == 75);
  CHECK(n <= kStatusCapacity);
  // Too small a buffer: nothing, and no write past its end.
  char small[20];
  memset(small, 'x', sizeof small);
  CHECK(format_status(small, 10, q, p, d) == 0);
  CHECK(small[10] == 'x');
}

static void test_pulse_widths() {
  CHECK(pulse_width_us(-90) == 544);
  CHECK(pulse_width_us(90) == 2400);
  CHECK(pulse_width_us(0) == 1472);
  CHECK(pulse_width_us(1) == 1482);   // 544 + 1856*91/180 = 1482.3
  CHECK(pulse_width_us(-45) == 1008);  // 544 + 1856*45/180 = 1008
  CHECK(pulse_width_us(500) == 2400);
  CHECK(pulse_width_us(-32768) == 544);
  for (int c = -90; c < 90; ++c) CHECK(pulse_width_us(c) < pulse_width_us(c + 1));
}

static void test_valid_commands() {
  CommandParser p;
  int16_t t[kServoCount] = {7, 7, 7, 7, 7, 7};
  CHECK(feed_str(p, "1 -2 30 -45 90 -90\n", t) == 1);
  CHECK(targets_are(t, 1, -2, 30, -45, 90, -90));
  CHECK(feed_str(p, "4 5 6 7 8 9\r\n", t) == 1);  // CRLF
  CHECK(targets_are(t, 4, 5, 6, 7, 8, 9));
  CHECK(feed_str(p, "+1 +0 -0 00090 0 0\n", t) == 1);
  CHECK(targets_are(t, 1, 0, 0, 90, 0, 0));
  CHECK(feed_str(p, "100 -200 91 -91 99999 -99999\n", t) == 1);  // clamped
  CHECK(targets_are(t, 90, -90, 90, -90, 90, -90));
  CHECK(feed_str(p, "  1\t2  3 4 5 6 \n", t) == 1);  // extra blanks are fine
  CHECK(targets_are(t, 1, 2, 3, 4, 5, 6));
  CHECK(feed_str(p, "1 1 1 1 1 1\n2 2 2 2 2 2\n", t) == 2);
  CHECK(targets_are(t, 2, 2, 2, 2, 2, 2));
  CHECK(p.dropped_lines() == 0);
  // Empty lines are no command and no error.
  CHECK(feed_str(p, "\n\r\n\n", t) == 0);
  CHECK(p.dropped_lines() == 0);
}

static void test_malformed_commands_are_dropped() {
  const char* bad[] = {
      "1.5 0 0 0 0 0\n",        // float
      "1 2 3 4 5\n",            // short
      "1 2 3 4 5 6 7\n",        // long
      "1 2 3 4 5 x\n",          // junk
      "None None None None None None\n",
      "1 2 3 4 5 6x\n",
      "- 1 2 3 4 5 6\n",
      "1 2 3 4 5 --6\n",
      "1,2,3,4,5,6\n",
      "1 2 3 4 5 6\r\r\n",
      "1 2 3\r4 5 6\n",
      "123456 0 0 0 0 0\n",     // too many digits
      "nan 0 0 0 0 0\n",
  };
  const size_t n = sizeof bad / sizeof bad[0];
  CommandParser p;
  int16_t t[kServoCount] = {7, 7, 7, 7, 7, 7};
  for (size_t i = 0; i < n; ++i) {
    CHECK(feed_str(p, bad[i], t) == 0);
    CHECK(targets_are(t, 7, 7, 7, 7, 7, 7));
  }
  CHECK(p.dropped_lines() == n);
  // NUL bytes inside a line.
  const char with_nul[] = "1 2 3\0 4 5 6\n";
  CHECK(feed_all(p, with_nul, sizeof with_nul - 1, t) == 0);
  // The next good line goes through at once: no stall, no leftovers.
  CHECK(feed_str(p, "10 20 30 40 50 60\n", t) == 1);
  CHECK(targets_are(t, 10, 20, 30, 40, 50, 60));
}

static void test_line_length_limit() {
  CommandParser p;
  int16_t t[kServoCount] = {0, 0, 0, 0, 0, 0};
  char line[200];
  // Exactly kMaxCommandLength bytes before the LF: accepted.
  const char* cmd = "1 2 3 4 5 6";
  size_t len = strlen(cmd);
  memset(line, ' ', sizeof line);
  memcpy(line, cmd, len);
  line[kMaxCommandLength] = '\n';
  CHECK(feed_all(p, line, kMaxCommandLength + 1, t) == 1);
  CHECK(targets_are(t, 1, 2, 3, 4, 5, 6));
  // One byte more: the whole line is dropped...
  memcpy(line, "9 9 9 9 9 9", len);
  line[kMaxCommandLength] = ' ';
  line[kMaxCommandLength + 1] = '\n';
  CHECK(feed_all(p, line, kMaxCommandLength + 2, t) == 0);
  CHECK(targets_are(t, 1, 2, 3, 4, 5, 6));
  // ...however long it goes on, and the next line is read normally.
  memset(line, '5', sizeof line);
  for (int k = 0; k < 10; ++k) CHECK(feed_all(p, line, sizeof line, t) == 0);
  CHECK(feed_str(p, "\n-3 -3 -3 -3 -3 -3\n", t) == 1);
  CHECK(targets_are(t, -3, -3, -3, -3, -3, -3));
  CHECK(p.dropped_lines() == 2);
}

static void test_slew() {
  Slew s;
  for (uint8_t i = 0; i < kServoCount; ++i) CHECK(s.angles()[i] == 0);
  const int16_t target[kServoCount] = {3, -2, 0, 90, -90, 1};
  s.set_targets(target);
  s.step();
  CHECK(targets_are(s.angles(), 1, -1, 0, 1, -1, 1));
  s.step();
  CHECK(targets_are(s.angles(), 2, -2, 0, 2, -2, 1));
  s.step();
  CHECK(targets_are(s.angles(), 3, -2, 0, 3, -3, 1));
  for (int k = 0; k < 200; ++k) s.step();
  CHECK(targets_are(s.angles(), 3, -2, 0, 90, -90, 1));
  // Targets are clamped even when set directly.
  const int16_t wild[kServoCount] = {1000, -1000, 91, -91, 0, 0};
  s.set_targets(wild);
  CHECK(targets_are(s.targets(), 90, -90, 90, -90, 0, 0));
  for (int k = 0; k < 400; ++k) s.step();
  CHECK(targets_are(s.angles(), 90, -90, 90, -90, 0, 0));
}

int main() {
  test_status_format();
  test_pulse_widths();
  test_valid_commands();
  test_malformed_commands_are_dropped();
  test_line_length_limit();
  test_slew();
  printf("%d checks, %d failures\n", checks, failures);
  return failures == 0 ? 0 : 1;
}
