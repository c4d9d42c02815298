// Bounded random-bytes fuzzer of the portable core (seeded, reproducible).
//
// usage: core_fuzz SEED ITERATIONS MAX_SECONDS
// Feeds random streams (biased toward the command grammar so that many lines
// are nearly valid) to the parser and slew, and checks after every byte and
// step: targets and angles stay within +/-90, an angle moves by at most one
// degree per step, every status line is well formed and fits its buffer.
// Build with -fsanitize=address,undefined so memory errors abort.
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "umirobot_core.h"

using namespace umirobot;

static uint64_t state;
static uint32_t next_random() {  // xorshift64*
  state ^= state >> 12;
  state ^= state << 25;
  state ^= state >> 27;
  return static_cast<uint32_t>((state * 2685821657736338717ULL) >> 32);
}

static uint8_t random_byte() {
  static const char grammar[] = "0123456789 -+\n\r\t.";
  const uint32_t r = next_random();
  if (r % 4 == 0) return static_cast<uint8_t>(next_random());  // anything at all
  return static_cast<uint8_t>(grammar[next_random() % (sizeof grammar - 1)]);
}

// Append a nearly valid command line (5..7 numbers, sometimes mutated) to buf.
static size_t near_valid_line(char* buf, size_t cap) {
  size_t n = 0;
  const uint32_t count = 5 + next_random() % 3;
  for (uint32_t k = 0; k < count && n + 16 < cap; ++k) {
    if (k > 0) buf[n++] = ' ';
    const long value = static_cast<long>(next_random() % 2001) - 1000;
    const long scaled = (next_random() % 2) ? value / 10 : value;  // many within +/-100
    n += static_cast<size_t>(snprintf(buf + n, cap - n, "%ld", scaled));
    if (next_random() % 40 == 0) buf[n++] = static_cast<char>(random_byte());
  }
  if (next_random() % 3 == 0) buf[n++] = '\r';
  buf[n++] = '\n';
  return n;
}

static int fail(const char* what, unsigned long iteration) {
  fprintf(stderr, "FAIL at iteration %lu: %s\n", iteration, what);
  return 1;
}

int main(int argc, char** argv) {
  if (argc != 4) {
    fprintf(stderr, "usage: %s SEED ITERATIONS MAX_SECONDS\n", argv[0]);
    return 2;
  }
  state = strtoull(argv[1], NULL, 10) * 0x9E3779B97F4A7C15ULL + 1;
  const unsigned long iterations = strtoul(argv[2], NULL, 10);
  const double max_seconds = strtod(argv[3], NULL);
  const clock_t start = clock();

  unsigned long accepted = 0, bytes = 0, done = 0;
  for (unsigned long it = 0; it < iterations; ++it) {
    if ((it & 63) == 0 && static_cast<double>(clock() - start) / CLOCKS_PER_SEC > max_seconds) break;
    CommandParser parser;
    Slew slew;
    // A stream of random bytes and nearly valid lines, in random order.
    char stream[1024];
    size_t length = 0;
    while (length < sizeof stream - 64 && next_random() % 16 != 0) {
      if (next_random() % 2) {
        length += near_valid_line(stream + length, sizeof stream - length);
      } else {
        for (uint32_t k = next_random() % 40; k > 0; --k) stream[length++] = static_cast<char>(random_byte());
      }
    }
    for (size_t k = 0; k < length; ++k) {
      int16_t targets[kServoCount] = {12345, 12345, 12345, 12345, 12345, 12345};
      ++bytes;
      if (parser.feed(static_cast<uint8_t>(stream[k]), targets)) {
        ++accepted;
        for (uint8_t i = 0; i < kServoCount; ++i) {
          if (targets[i] < -kLimitDeg || targets[i] > kLimitDeg) return fail("target outside +/-90", it);
        }
        slew.set_targets(targets);
      }
      if (next_random() % 8 == 0) {
        int16_t before[kServoCount];
        memcpy(before, slew.angles(), sizeof before);
        slew.step();
        for (uint8_t i = 0; i < kServoCount; ++i) {
          const int16_t a = slew.angles()[i];
          if (a < -kLimitDeg || a > kLimitDeg) return fail("angle outside +/-90", it);
          if (a - before[i] > 1 || before[i] - a > 1) return fail("slew faster than 1 degree", it);
          const uint16_t w = pulse_width_us(a);
          if (w < kPulseMinUs || w > kPulseMaxUs) return fail("pulse outside 544..2400", it);
        }
        uint16_t pots[kPotCount];
        uint8_t digital[kDigitalCount];
        for (uint8_t i = 0; i < kPotCount; ++i) pots[i] = static_cast<uint16_t>(next_random());
        for (uint8_t i = 0; i < kDigitalCount; ++i) digital[i] = static_cast<uint8_t>(next_random());
        char line[kStatusCapacity + 1];
        line[kStatusCapacity] = '#';
        const size_t n = format_status(line, kStatusCapacity, slew.angles(), pots, digital);
        if (n == 0 || n > 75) return fail("status line length", it);
        if (line[kStatusCapacity] != '#') return fail("status line overran its buffer", it);
        if (memcmp(line + n - 5, "UMI\r\n", 5) != 0 || memcmp(line, "6 ", 2) != 0)
          return fail("status line framing", it);
      }
    }
    ++done;
  }
  printf("iterations %lu bytes %lu accepted %lu\n", done, bytes, accepted);
  return 0;
}
