// Runs the firmware loop of the portable core on a byte stream, so the host
// tests can compare it with an independent Python model of the protocol.
//
// usage: core_driver BYTES_PER_LOOP EXTRA_LOOPS < stream
// Each loop does what UMIRobot.ino's loop() does: slew one step, parse up to
// BYTES_PER_LOOP received bytes, print one status line (pots = 100*i + 3,
// digital inputs = i % 2). After the stream ends it runs EXTRA_LOOPS more.
#include <stdio.h>
#include <stdlib.h>

#include "umirobot_core.h"

using namespace umirobot;

int main(int argc, char** argv) {
  if (argc != 3) {
    fprintf(stderr, "usage: %s BYTES_PER_LOOP EXTRA_LOOPS < stream\n", argv[0]);
    return 2;
  }
  const long per_loop = strtol(argv[1], NULL, 10);
  long extra = strtol(argv[2], NULL, 10);
  if (per_loop < 1 || extra < 0) return 2;

  CommandParser parser;
  Slew slew;
  uint16_t pots[kPotCount];
  uint8_t digital[kDigitalCount];
  for (uint8_t i = 0; i < kPotCount; ++i) pots[i] = static_cast<uint16_t>(100 * i + 3);
  for (uint8_t i = 0; i < kDigitalCount; ++i) digital[i] = i % 2;

  bool ended = false;
  while (!ended || extra-- > 0) {
    slew.step();
    int16_t targets[kServoCount];
    for (long n = 0; n < per_loop && !ended; ++n) {
      const int c = getchar();
      if (c == EOF) {
        ended = true;
      } else if (parser.feed(static_cast<uint8_t>(c), targets)) {
        slew.set_targets(targets);
      }
    }
    char line[kStatusCapacity];
    const size_t length = format_status(line, sizeof line, slew.angles(), pots, digital);
    fwrite(line, 1, length, stdout);
  }
  fprintf(stderr, "dropped %u\n", static_cast<unsigned>(parser.dropped_lines()));
  return 0;
}
