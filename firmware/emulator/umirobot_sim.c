/*
 * umirobot_sim.c - an emulated Arduino UNO for the UMIRobot, on libsimavr.
 *
 * Runs a firmware ELF on an ATmega328P at 16 MHz, in real time:
 *   - UART0 <-> a pseudo-terminal, so pyserial (or the original host program)
 *     talks to it like to a board on /dev/ttyACM0;
 *   - the servo pins 3, 5, 6, 9, 10, 11 are watched, and every pulse width is
 *     measured from the pin edges with the cycle counter;
 *   - the potentiometers (A0..A5) and digital inputs (2, 4, 7, 8, 12) are set
 *     from control commands.
 *
 * usage: umirobot_sim FIRMWARE.elf [--speed FACTOR]
 *   FACTOR 1 (default) = real time; 0 = as fast as possible.
 *
 * Standard output, one line each: first "pty /dev/pts/N", then one reply per
 * command line read from standard input:
 *   pot I VOLTS      set potentiometer I (0..5) to VOLTS (0..5)    -> ok
 *   adc I COUNTS     set potentiometer I to give COUNTS (0..1023)  -> ok
 *   din I 0|1        set digital input I (0..4); 1 = open          -> ok
 *   pulses           -> "pulses W0 .. W5" last pulse widths in us (-1: none yet)
 *   periods          -> "periods P0 .. P5" last rising-edge periods in us
 *   counts           -> "counts N0 .. N5" pulses seen on each pin
 *   time             -> "time SIM_SECONDS WALL_SECONDS"
 *   reset            reset the MCU (like the DTR pulse of opening a real UNO) -> ok
 *   quit             exit
 * Errors answer "error <what was wrong and what was expected>".
 * The harness exits when its standard input closes or its parent dies, so it
 * never outlives the program that started it.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#if defined(__APPLE__)
#include <util.h> /* openpty */
#else
#include <pty.h>
#endif
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define F_CPU 16000000u
#define AVCC_MV 5000u
#define N_SERVOS 6
#define N_POTS 6
#define N_DIGITAL 5
#define SERVICE_CYCLES (F_CPU / 2000u) /* poll I/O every 0.5 ms of simulated time */
#define BUF_SIZE 8192
/* Unread output beyond this is thrown away: a real UNO's USB bridge does not
 * queue lines for a port nobody has open. ~70 status lines, just under the
 * 4 KiB a Linux tty holds for its reader. */
#define STALE_OUTPUT_BYTES 4000

typedef struct {
  char port;
  int bit;
} pin_t;

static const pin_t servo_pins[N_SERVOS] = {{'D', 3}, {'D', 5}, {'D', 6}, {'B', 1}, {'B', 2}, {'B', 3}};
static const pin_t digital_pins[N_DIGITAL] = {{'D', 2}, {'D', 4}, {'D', 7}, {'B', 0}, {'B', 4}};

static avr_t *avr;
static FILE *ctl_out;
static int pty_master = -1, pty_slave = -1;
static avr_irq_t *uart_input;
static int uart_xoff;

static unsigned char tx_buf[BUF_SIZE]; /* firmware -> pty */
static size_t tx_len;
static unsigned char rx_buf[BUF_SIZE]; /* pty -> firmware */
static size_t rx_len;

static struct {
  avr_cycle_count_t rise;
  int high;
  double width_us;
  double period_us;
  unsigned long count;
} servo[N_SERVOS];

static uint8_t digital_state[N_DIGITAL];

static void reply(const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  vfprintf(ctl_out, fmt, ap);
  va_end(ap);
  fputc('\n', ctl_out);
  fflush(ctl_out);
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void quiet_logger(avr_t *a, const int level, const char *fmt, va_list ap) {
  (void)a;
  if (level <= LOG_WARNING) vfprintf(stderr, fmt, ap);
}

/* ------------------------------------------------------------ callbacks -- */

static void on_uart_output(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (tx_len < BUF_SIZE) tx_buf[tx_len++] = (unsigned char)value;
}

static void on_uart_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  uart_xoff = 0;
}

static void on_uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  uart_xoff = 1;
}

static void on_servo_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  int i = (int)(intptr_t)param;
  const avr_cycle_count_t now = avr->cycle;
  if (value && !servo[i].high) {
    if (servo[i].count > 0 || servo[i].rise != 0)
      servo[i].period_us = (double)(now - servo[i].rise) * 1e6 / F_CPU;
    servo[i].rise = now;
    servo[i].high = 1;
  } else if (!value && servo[i].high) {
    servo[i].width_us = (double)(now - servo[i].rise) * 1e6 / F_CPU;
    servo[i].high = 0;
    servo[i].count++;
  }
}

/* ------------------------------------------------------------- inputs -- */

static void apply_digital_inputs(void) {
  /* An "external" level for the input pins, so simavr keeps it even when
   * the firmware rewrites PORTx (the pull-up bit) for other pins. */
  const char ports[2] = {'B', 'D'};
  for (int k = 0; k < 2; ++k) {
    avr_ioport_external_t ext = {.name = ports[k], .mask = 0, .value = 0};
    for (int i = 0; i < N_DIGITAL; ++i) {
      if (digital_pins[i].port != ports[k]) continue;
      ext.mask |= 1u << digital_pins[i].bit;
      if (digital_state[i]) ext.value |= 1u << digital_pins[i].bit;
    }
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(ports[k]), &ext);
  }
  for (int i = 0; i < N_DIGITAL; ++i) {
    avr_irq_t *pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(digital_pins[i].port), digital_pins[i].bit);
    avr_raise_irq(pin, digital_state[i]);
  }
}

static void set_adc_millivolts(int channel, uint32_t mv) {
  avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel), mv);
}

/* ----------------------------------------------------------- commands -- */

static int parse_index(const char *s, int n, int *out) {
  char *end;
  long v = strtol(s, &end, 10);
  if (end == s || *end != '\0' || v < 0 || v >= n) return 0;
  *out = (int)v;
  return 1;
}

static void print_array(const char *name, int what) {
  char line[256];
  int n = snprintf(line, sizeof line, "%s", name);
  for (int i = 0; i < N_SERVOS; ++i) {
    if (what == 2) {
      n += snprintf(line + n, sizeof line - n, " %lu", servo[i].count);
    } else {
      double v = what == 0 ? servo[i].width_us : servo[i].period_us;
      n += snprintf(line + n, sizeof line - n, " %.3f", v);
    }
  }
  reply("%s", line);
}

static double t_start;
static avr_cycle_count_t cycle_start;

static int handle_command(char *line) {
  char *argv[4] = {0};
  int argc = 0;
  for (char *tok = strtok(line, " \t\r"); tok && argc < 4; tok = strtok(NULL, " \t\r")) argv[argc++] = tok;
  if (argc == 0) return 1;
  int i;
  if (!strcmp(argv[0], "pot") || !strcmp(argv[0], "adc")) {
    if (argc != 3 || !parse_index(argv[1], N_POTS, &i)) {
      reply("error usage: %s INDEX(0..5) %s", argv[0], argv[0][0] == 'p' ? "VOLTS(0..5)" : "COUNTS(0..1023)");
      return 1;
    }
    char *end;
    double v = strtod(argv[2], &end);
    if (end == argv[2] || *end != '\0' || !isfinite(v)) {
      reply("error %s: '%s' is not a number", argv[0], argv[2]);
      return 1;
    }
    uint32_t mv;
    if (argv[0][0] == 'p') {
      if (v < 0 || v > AVCC_MV / 1000.0) {
        reply("error pot: %g V is outside 0..5 V", v);
        return 1;
      }
      mv = (uint32_t)lround(v * 1000.0);
    } else {
      if (v < 0 || v > 1023 || v != floor(v)) {
        reply("error adc: %s is not an integer count 0..1023", argv[2]);
        return 1;
      }
      /* simavr converts counts = mV * 1023 / AVcc (truncating): invert it exactly. */
      mv = (uint32_t)((v * AVCC_MV + 1022) / 1023);
    }
    set_adc_millivolts(i, mv);
    reply("ok");
  } else if (!strcmp(argv[0], "din")) {
    if (argc != 3 || !parse_index(argv[1], N_DIGITAL, &i) || (strcmp(argv[2], "0") && strcmp(argv[2], "1"))) {
      reply("error usage: din INDEX(0..4) 0|1");
      return 1;
    }
    digital_state[i] = argv[2][0] == '1';
    apply_digital_inputs();
    reply("ok");
  } else if (!strcmp(argv[0], "pulses")) {
    print_array("pulses", 0);
  } else if (!strcmp(argv[0], "periods")) {
    print_array("periods", 1);
  } else if (!strcmp(argv[0], "counts")) {
    print_array("counts", 2);
  } else if (!strcmp(argv[0], "time")) {
    reply("time %.6f %.6f", (double)avr->cycle / F_CPU, now_s() - t_start);
  } else if (!strcmp(argv[0], "reset")) {
    avr_reset(avr);
    apply_digital_inputs();
    for (int k = 0; k < N_SERVOS; ++k) servo[k].high = 0;
    cycle_start = avr->cycle; /* restart the wall-clock pacing */
    t_start = now_s();
    reply("ok");
  } else if (!strcmp(argv[0], "quit")) {
    return 0;
  } else {
    reply("error unknown command '%s' (expected pot, adc, din, pulses, periods, counts, time, reset, quit)",
          argv[0]);
  }
  return 1;
}

/* ------------------------------------------------------------ service -- */

static char ctl_line[512];
static size_t ctl_len;

/* Returns 0 when the harness should stop. */
static int service(pid_t parent) {
  /* Firmware output -> pty; throw away what nobody reads. */
  int unread = 0;
  if (ioctl(pty_slave, FIONREAD, &unread) == 0 && unread > STALE_OUTPUT_BYTES) tcflush(pty_slave, TCIFLUSH);
  if (tx_len > 0) {
    ssize_t n = write(pty_master, tx_buf, tx_len);
    if (n > 0) {
      memmove(tx_buf, tx_buf + n, tx_len - (size_t)n);
      tx_len -= (size_t)n;
    } else if (n < 0 && errno == EAGAIN) {
      tx_len = 0; /* the pty is full: drop, like a UART nobody listens to */
    }
  }
  /* pty -> firmware, as fast as the UART's input FIFO accepts it. */
  if (rx_len < BUF_SIZE) {
    ssize_t n = read(pty_master, rx_buf + rx_len, BUF_SIZE - rx_len);
    if (n > 0) rx_len += (size_t)n;
  }
  size_t fed = 0;
  while (fed < rx_len && !uart_xoff) avr_raise_irq(uart_input, rx_buf[fed++]);
  if (fed) {
    memmove(rx_buf, rx_buf + fed, rx_len - fed);
    rx_len -= fed;
  }
  /* Control commands. */
  struct pollfd pfd = {.fd = STDIN_FILENO, .events = POLLIN};
  while (poll(&pfd, 1, 0) > 0) {
    if (pfd.revents & (POLLHUP | POLLERR) && !(pfd.revents & POLLIN)) return 0;
    char c;
    ssize_t n = read(STDIN_FILENO, &c, 1);
    if (n <= 0) return 0; /* stdin closed: our owner is gone */
    if (c == '\n') {
      ctl_line[ctl_len] = '\0';
      ctl_len = 0;
      if (!handle_command(ctl_line)) return 0;
    } else if (ctl_len < sizeof ctl_line - 1) {
      ctl_line[ctl_len++] = c;
    }
  }
  if (getppid() != parent) return 0; /* orphaned */
  return 1;
}

static void throttle(double speed) {
  if (speed <= 0) return;
  const double sim = (double)(avr->cycle - cycle_start) / F_CPU / speed;
  const double wall = now_s() - t_start;
  if (sim > wall + 0.0002) {
    const double d = sim - wall;
    struct timespec ts = {.tv_sec = (time_t)d, .tv_nsec = (long)((d - floor(d)) * 1e9)};
    nanosleep(&ts, NULL);
  } else if (wall - sim > 0.25) {
    /* Too slow for real time (busy machine): run late rather than in bursts. */
    t_start += wall - sim - 0.25;
  }
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long) {
  (void)a;
  (void)how_long; /* throttle() keeps the wall-clock pace instead */
}

int main(int argc, char **argv) {
  /* Replies get their own stream; anything the libraries print goes to stderr. */
  int ctl_fd = dup(STDOUT_FILENO);
  dup2(STDERR_FILENO, STDOUT_FILENO);
  ctl_out = fdopen(ctl_fd, "w");
  const pid_t parent = getppid();

  double speed = 1.0;
  const char *elf = NULL;
  for (int i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--speed") && i + 1 < argc) {
      speed = atof(argv[++i]);
    } else if (argv[i][0] != '-' && !elf) {
      elf = argv[i];
    } else {
      fprintf(stderr, "usage: %s FIRMWARE.elf [--speed FACTOR]\n", argv[0]);
      return 2;
    }
  }
  if (!elf) {
    fprintf(stderr, "usage: %s FIRMWARE.elf [--speed FACTOR]\n", argv[0]);
    return 2;
  }

  avr_global_logger_set(quiet_logger);
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw) != 0) {
    fprintf(stderr, "umirobot_sim: cannot read the firmware ELF '%s'\n", elf);
    return 2;
  }
  strcpy(fw.mmcu, "atmega328p"); /* the UNO, whatever the ELF says */
  fw.frequency = F_CPU;
  fw.vcc = fw.avcc = fw.aref = AVCC_MV;
  avr = avr_make_mcu_by_name(fw.mmcu);
  if (!avr) {
    fprintf(stderr, "umirobot_sim: simavr has no atmega328p core\n");
    return 2;
  }
  avr_init(avr);
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU;
  avr->vcc = avr->avcc = avr->aref = AVCC_MV;
  avr->log = LOG_ERROR;
  avr->sleep = no_sleep;

  /* UART0 <-> pty (raw: no echo, no CR/LF translation). */
  if (openpty(&pty_master, &pty_slave, NULL, NULL, NULL) != 0) {
    perror("umirobot_sim: openpty");
    return 2;
  }
  struct termios tio;
  tcgetattr(pty_slave, &tio);
  cfmakeraw(&tio);
  cfsetspeed(&tio, B115200);
  tcsetattr(pty_slave, TCSANOW, &tio);
  fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_output, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_uart_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_uart_xoff, NULL);

  for (int i = 0; i < N_SERVOS; ++i) {
    avr_irq_t *pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(servo_pins[i].port), servo_pins[i].bit);
    avr_irq_register_notify(pin, on_servo_pin, (void *)(intptr_t)i);
    servo[i].width_us = servo[i].period_us = -1;
  }
  for (int i = 0; i < N_DIGITAL; ++i) digital_state[i] = 1; /* open: pulled up */
  apply_digital_inputs();
  for (int i = 0; i < N_POTS; ++i) set_adc_millivolts(i, AVCC_MV / 2); /* knobs half way */

  reply("pty %s", ttyname(pty_slave));

  t_start = now_s();
  cycle_start = avr->cycle;
  avr_cycle_count_t next_service = avr->cycle + SERVICE_CYCLES;
  for (;;) {
    const int state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) {
      fprintf(stderr, "umirobot_sim: the firmware %s at cycle %llu\n",
              state == cpu_Done ? "stopped" : "crashed", (unsigned long long)avr->cycle);
      return 3;
    }
    if (avr->cycle >= next_service || avr->cycle + SERVICE_CYCLES < next_service) {
      next_service = avr->cycle + SERVICE_CYCLES;
      if (!service(parent)) break;
      throttle(speed);
    }
  }
  avr_terminate(avr);
  return 0;
}
