// Firmware in the loop: runs the prototype's ATmega328P boards (.elf) in simavr, their UART0s
// bridged to pseudo-terminals that pyserial opens like USB serial ports.
//
//   ankle-simavr [SERVO.elf] [--sensor STREAMER.elf] [--plant] [--step S]
//                [--port PORT-LETTER PIN] [--duration SIM_S] [--seed N]
//
// The servo board's pulses on pin 9 are measured from the simulated GPIO. The sensing board
// has ten simulated MLX90393 behind a TCA9548A on its TWI (sensor_bus.c) and an ankle encoder
// on A0 (0..5 V over -90..+90 deg). Both boards run in lockstep with each other, in slices of
// 100 us of simulated time, and never ahead of real time (the host's deployer runs on the wall
// clock), so simulated time tracks the host's; up to 20 ms behind they catch up, beyond that
// (the machine busy) they do not rush: the stall is counted and printed at exit.
//
// With --plant the harness also runs in lockstep with a plant (the Python ankle and sensor
// simulators) over stdin/stdout: every --step seconds of simulated time (default 0.01, the
// control period) it prints `step T WIDTH_US` (the last servo pulse width, 0 before the first)
// and waits for the plant's `sample T_END ANKLE_DEG TEMP_DEGC F0 .. F29` (the ten chips' x, y,
// z in uT at T_END; the first, for t 0, before the run starts); the chips read the field at
// the instant their conversion ends, interpolated between the samples. Before a sample the
// plant may send, applied at once:
//   fault chip K none|nack|stuck|error    fault bus hang|none
//   noise sensor|servo P    (each byte the sensing board sends / the servo board receives gets
//                            one bit flipped with probability P)
//   reset sensor            (a brown-out: the streamer restarts; the chips keep power)
// Without --plant the chips see no field at 25 degC.
//
// stdout, one line each, flushed:
//   {"servo_port": "/dev/pts/N", "sensor_port": ..., "mcu": "atmega328p", "f_cpu": 16000000}
//   pulse RISE_S WIDTH_US   every high pulse on the servo pin (simulated time)
//   in TIME_S BYTES         bytes handed to the servo board's UART
// and with --sensor:
//   frame TIME_S SEQ        the last byte of SENSOR packet SEQ left the streamer's UART
//   command TIME_S SENSOR_SEQ DEG  the servo board's UART got a SERVO packet (answering SENSOR_SEQ)
//   conv TIME_S             chip 0 (rear m1) finished a conversion
//   stall TIME_S MS         the boards were this far behind real time, and time slipped
// The ptys' slaves stay open here, so a client may close and reopen them (as after a replug).
// SIGINT/SIGTERM, the end of stdin (with --plant) or of the parent process end it (exit 0);
// a crashed firmware exits 1.
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sensor_bus.h"
#include "sim_avr.h"
#include "sim_elf.h"

static volatile sig_atomic_t stopping = 0;
static void on_signal(int sig) { (void)sig; stopping = 1; }

// A byte-level view of a framed stream (hardware/PROTOCOL.md), for timing lines only: the
// header's type, seq and length, and where the packet ends. No CRC check (the host checks).
typedef struct {
  uint8_t head[7];
  int have;
  long remaining;  // bytes after the header until the packet's end
  uint8_t type;
  uint16_t seq;
  uint8_t payload[6];
} frame_watch_t;

typedef struct {
  const char* name;
  avr_t* avr;
  int master, slave;
  char port[256];
  int xon;
  avr_irq_t* uart_in;
  uint8_t inbuf[4096];
  size_t in_len, in_done;
  uint8_t outbuf[8192];
  size_t out_len;
  double noise;  // probability that a byte gets one bit flipped on this board's noisy side
  frame_watch_t watch;
} board_t;

static board_t boards[2];
static int n_boards = 0;
static board_t* servo = NULL;
static board_t* sensor = NULL;
static sensor_bus_t bus;
static int extra_lines = 0;  // frame/command/conv lines (with --sensor)
static avr_cycle_count_t rise_cycle = 0;
static int pin_high = 0;
static double last_width_us = 0.0;
static uint64_t rng_state = 0x9E3779B97F4A7C15ull;

typedef struct { double t_s, ankle_deg, temperature_degC, field_uT[3 * BUS_CHIPS]; } sample_t;
static sample_t previous, next;  // the field is interpolated between them

static double sim_s(const board_t* b) { return (double)b->avr->cycle / b->avr->frequency; }

static double uniform(void) {  // xorshift64*
  rng_state ^= rng_state >> 12; rng_state ^= rng_state << 25; rng_state ^= rng_state >> 27;
  return (double)((rng_state * 2685821657736338717ull) >> 11) / 9007199254740992.0;
}
static uint8_t noisy(const board_t* b, uint8_t byte) {
  if (b->noise > 0 && uniform() < b->noise) byte ^= (uint8_t)(1u << (int)(8 * uniform()));
  return byte;
}

static void watch_byte(board_t* b, uint8_t byte, double t) {
  frame_watch_t* w = &b->watch;
  if (w->remaining > 0) {
    long at = (long)((w->head[5] | w->head[6] << 8)) + 2 - w->remaining;  // payload offset
    if (at >= 0 && at < 6) w->payload[at] = byte;
    if (--w->remaining == 0) {
      if (w->type == 1 && b == sensor) printf("frame %.6f %u\n", t, w->seq);
      if (w->type == 2 && b == servo) {
        float angle;
        memcpy(&angle, w->payload, 4);  // little-endian, as the host
        printf("command %.6f %u %.4f\n", t, (unsigned)(w->payload[4] | w->payload[5] << 8), angle);
      }
      w->have = 0;
    }
    return;
  }
  w->head[w->have++] = byte;
  if ((w->have == 1 && byte != 0xA5) || (w->have == 2 && byte != 0x5A)) { w->have = 0; return; }
  if (w->have == 7) {
    w->type = w->head[2];
    w->seq = (uint16_t)(w->head[3] | w->head[4] << 8);
    w->remaining = (long)(w->head[5] | w->head[6] << 8) + 2;
    if (w->remaining > 600) w->remaining = 0;
    w->have = 0;
  }
}

static void on_uart_out(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  board_t* b = param;
  uint8_t byte = (uint8_t)value;
  if (extra_lines) watch_byte(b, byte, sim_s(b));
  if (b == sensor) byte = noisy(b, byte);
  if (b->out_len < sizeof b->outbuf) b->outbuf[b->out_len++] = byte;
}
static void on_xon(struct avr_irq_t* irq, uint32_t value, void* param) { (void)irq; (void)value; ((board_t*)param)->xon = 1; }
static void on_xoff(struct avr_irq_t* irq, uint32_t value, void* param) { (void)irq; (void)value; ((board_t*)param)->xon = 0; }

static void on_pin(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  int high = value != 0;
  if (high == pin_high) return;
  pin_high = high;
  if (high) {
    rise_cycle = servo->avr->cycle;
  } else if (rise_cycle) {
    last_width_us = 1e6 * (double)(servo->avr->cycle - rise_cycle) / servo->avr->frequency;
    printf("pulse %.6f %.3f\n", (double)rise_cycle / servo->avr->frequency, last_width_us);
  }
}

static void on_conversion_field(void* ctx, int chip, double t_s, double out[4]) {
  (void)ctx;
  double span = next.t_s - previous.t_s, f = span > 0 ? (t_s - previous.t_s) / span : 1.0;
  f = f < 0 ? 0 : f > 1 ? 1 : f;
  out[0] = previous.temperature_degC + f * (next.temperature_degC - previous.temperature_degC);
  for (int a = 0; a < 3; ++a) {
    double p = previous.field_uT[3 * chip + a], n = next.field_uT[3 * chip + a];
    out[1 + a] = p + f * (n - p);
  }
  if (chip == 0 && extra_lines) printf("conv %.6f\n", t_s);
}

static double wall_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

// Move bytes between a pty and its simulated UART (never blocks).
static void bridge(board_t* b) {
  if (b->in_done == b->in_len) {
    ssize_t n = read(b->master, b->inbuf, sizeof b->inbuf);
    b->in_len = n > 0 ? (size_t)n : 0;
    b->in_done = 0;
    if (n > 0 && b == servo) printf("in %.6f %zd\n", sim_s(b), n);
  }
  while (b->xon && b->in_done < b->in_len) {
    uint8_t byte = b->inbuf[b->in_done++];
    if (extra_lines) watch_byte(b, byte, sim_s(b));
    avr_raise_irq(b->uart_in, b == servo ? noisy(b, byte) : byte);
  }
  if (b->out_len) {
    ssize_t n = write(b->master, b->outbuf, b->out_len);
    if (n > 0) { memmove(b->outbuf, b->outbuf + n, b->out_len - (size_t)n); b->out_len -= (size_t)n; }
    else if (n < 0 && errno != EAGAIN) b->out_len = 0;  // nobody reading: lost, as on a real port
  }
}

static int open_board(board_t* b, const char* name, const char* elf) {
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw) != 0) { fprintf(stderr, "ankle-simavr: cannot read %s\n", elf); return 2; }
  b->name = name;
  b->avr = avr_make_mcu_by_name(fw.mmcu[0] ? fw.mmcu : "atmega328p");
  if (!b->avr) { fprintf(stderr, "ankle-simavr: unknown MCU %s\n", fw.mmcu); return 2; }
  avr_init(b->avr);
  b->avr->log = 1;  // warnings and errors only
  avr_load_firmware(b->avr, &fw);
  b->avr->frequency = fw.frequency ? fw.frequency : 16000000;  // the Uno's crystal
  b->avr->vcc = b->avr->avcc = b->avr->aref = 5000;          // mV: the Uno's 5 V, AREF = AVCC
  uint32_t flags = 0;  // no console echo of the UART: its bytes belong to the pty
  avr_ioctl(b->avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(b->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  b->xon = 1;
  b->uart_in = avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, b);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, b);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, b);
  if (openpty(&b->master, &b->slave, b->port, NULL, NULL) != 0) { perror("ankle-simavr: openpty"); return 1; }
  struct termios raw;
  tcgetattr(b->slave, &raw);
  cfmakeraw(&raw);
  tcsetattr(b->slave, TCSANOW, &raw);
  fcntl(b->master, F_SETFL, fcntl(b->master, F_GETFL) | O_NONBLOCK);
  return 0;
}

static void set_encoder(double ankle_deg) {  // A0: 0..5 V over -90..+90 deg
  double mv = 2500.0 + ankle_deg * (5000.0 / 180.0);
  mv = mv < 0 ? 0 : mv > 5000 ? 5000 : mv;
  avr_raise_irq(avr_io_getirq(sensor->avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0), (uint32_t)mv);
}

static int parse_sample(const char* line, sample_t* s) {
  const char* p = line + 6;
  char* end;
  double v[3 + 3 * BUS_CHIPS];
  for (int k = 0; k < 3 + 3 * BUS_CHIPS; ++k) {
    v[k] = strtod(p, &end);
    if (end == p) return 0;
    p = end;
  }
  s->t_s = v[0]; s->ankle_deg = v[1]; s->temperature_degC = v[2];
  memcpy(s->field_uT, v + 3, sizeof s->field_uT);
  return 1;
}

// One line from the plant; returns 1 for a sample, 0 for a command, -1 for an error.
static int plant_line(const char* line) {
  int k;
  char what[16];
  double p;
  if (!strncmp(line, "sample ", 7)) {
    sample_t s;
    if (!parse_sample(line, &s)) return -1;
    previous = next;
    next = s;
    if (sensor) set_encoder(previous.ankle_deg);
    return 1;
  }
  if (sscanf(line, "fault chip %d %15s", &k, what) == 2 && k >= 0 && k < BUS_CHIPS) {
    int f = !strcmp(what, "nack") ? CHIP_NACK : !strcmp(what, "stuck") ? CHIP_STUCK : !strcmp(what, "error") ? CHIP_ERROR : CHIP_OK;
    if (f == CHIP_OK && strcmp(what, "none")) return -1;
    bus.chips[k].fault = f;
    return 0;
  }
  if (sscanf(line, "fault bus %15s", what) == 1) { bus.hang = !strcmp(what, "hang"); return 0; }
  if (sscanf(line, "noise %15s %lf", what, &p) == 2 && p >= 0 && p <= 1) {
    board_t* b = !strcmp(what, "sensor") ? sensor : !strcmp(what, "servo") ? servo : NULL;
    if (!b) return -1;
    b->noise = p;
    return 0;
  }
  if (!strncmp(line, "reset sensor", 12) && sensor) { avr_reset(sensor->avr); return 0; }
  return -1;
}

// Block until the plant's next sample (commands before it applied); 0 when stdin ended.
static int await_sample(void) {
  char line[2048];
  fflush(stdout);
  while (fgets(line, sizeof line, stdin)) {
    int r = plant_line(line);
    if (r == 1) return 1;
    if (r < 0) { fprintf(stderr, "ankle-simavr: plant line not understood: %.80s", line); return 0; }
  }
  return 0;
}

int main(int argc, char** argv) {
  const char *servo_elf = NULL, *sensor_elf = NULL;
  char port = 'B';
  int pin = 1;  // Uno pin 9 = PB1 = OC1A
  int plant = 0;
  double duration = -1.0, step = 0.01;
  for (int k = 1; k < argc; ++k) {
    if (!strcmp(argv[k], "--port") && k + 2 < argc) { port = argv[k + 1][0]; pin = atoi(argv[k + 2]); k += 2; }
    else if (!strcmp(argv[k], "--duration") && k + 1 < argc) duration = atof(argv[++k]);
    else if (!strcmp(argv[k], "--sensor") && k + 1 < argc) sensor_elf = argv[++k];
    else if (!strcmp(argv[k], "--plant")) plant = 1;
    else if (!strcmp(argv[k], "--step") && k + 1 < argc) step = atof(argv[++k]);
    else if (!strcmp(argv[k], "--seed") && k + 1 < argc) rng_state ^= strtoull(argv[++k], NULL, 10) * 0xD1B54A32D192ED03ull;
    else if (argv[k][0] != '-' && !servo_elf) servo_elf = argv[k];
    else { fprintf(stderr, "ankle-simavr: unknown argument %s\n", argv[k]); return 2; }
  }
  if (!servo_elf && !sensor_elf) {
    fprintf(stderr, "usage: ankle-simavr [SERVO.elf] [--sensor STREAMER.elf] [--plant] [--step S] [--port B 1] [--duration SIM_S] [--seed N]\n");
    return 2;
  }
  if (pin < 0 || pin > 7) { fprintf(stderr, "ankle-simavr: --port pin=%d: must be 0..7\n", pin); return 2; }
  if (!(step >= 1e-4 && step <= 1.0)) { fprintf(stderr, "ankle-simavr: --step %g: must be 0.0001..1 s\n", step); return 2; }
  int rc;
  if (servo_elf) {
    servo = &boards[n_boards++];
    if ((rc = open_board(servo, "servo", servo_elf))) return rc;
    avr_irq_register_notify(avr_io_getirq(servo->avr, AVR_IOCTL_IOPORT_GETIRQ(port), pin), on_pin, NULL);
  }
  if (sensor_elf) {
    sensor = &boards[n_boards++];
    if ((rc = open_board(sensor, "sensor", sensor_elf))) return rc;
    sensor_bus_attach(&bus, sensor->avr, on_conversion_field, NULL);
    extra_lines = 1;
    for (int k = 0; k < 3 * BUS_CHIPS; ++k) previous.field_uT[k] = next.field_uT[k] = 0.0;
    previous.temperature_degC = next.temperature_degC = 25.0;
    set_encoder(0.0);
  }
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the process that started it
  signal(SIGPIPE, SIG_IGN);

  printf("{");
  if (servo) printf("\"servo_port\": \"%s\", ", servo->port);
  if (sensor) printf("\"sensor_port\": \"%s\", ", sensor->port);
  printf("\"mcu\": \"%s\", \"f_cpu\": %u}\n", boards[0].avr->mmcu, (unsigned)boards[0].avr->frequency);
  fflush(stdout);
  if (plant && !await_sample()) return 0;
  if (plant) { previous = next; if (sensor) set_encoder(next.ankle_deg); }

  // bytes written before the boards have booted wait in the ptys until the bridge runs
  const avr_cycle_count_t boot = boards[0].avr->frequency / 50, slice = boards[0].avr->frequency / 10000;  // 20 ms, 100 us
  int state = cpu_Running;
  for (int i = 0; i < n_boards; ++i)
    while (boards[i].avr->cycle < boot) avr_run(boards[i].avr);  // Serial.begin and the timer set-up
  const avr_cycle_count_t step_cycles = (avr_cycle_count_t)(step * boards[0].avr->frequency + 0.5);
  avr_cycle_count_t next_step = boot;  // the plant's first sample is for the end of the boot
  previous.t_s = next.t_s = sim_s(&boards[0]);
  // A little behind the wall clock, the boards run flat out to catch up; more than CATCH_UP_S
  // behind (a stall: the machine busy), they do not (the host would see simulated time rush
  // by): the stall is counted and time slips.
  const double CATCH_UP_S = 0.02;
  double behind_max = 0.0, slipped_s = 0.0;
  unsigned slips = 0;
  double t0 = wall_s();
  const double sim0 = sim_s(&boards[0]);
  while (!stopping && state != cpu_Done && state != cpu_Crashed) {
    avr_cycle_count_t until = boards[0].avr->cycle + slice;
    for (int i = 0; i < n_boards && state != cpu_Done && state != cpu_Crashed; ++i)
      while (boards[i].avr->cycle < until) {
        state = avr_run(boards[i].avr);
        if (state == cpu_Done || state == cpu_Crashed) break;
      }
    if (sensor) sensor_bus_update(&bus);
    for (int i = 0; i < n_boards; ++i) bridge(&boards[i]);
    if (plant && boards[0].avr->cycle >= next_step) {
      printf("step %.6f %.3f\n", sim_s(&boards[0]), last_width_us);
      if (!await_sample()) break;
      next_step += step_cycles;
    }
    fflush(stdout);
    double ahead = (sim_s(&boards[0]) - sim0) - (wall_s() - t0);  // real time: never run ahead
    if (ahead > 0.001) {  // a sleep shorter than the scheduler's tick would overshoot
      struct timespec d = {0, (long)(ahead * 1e9)};
      nanosleep(&d, NULL);
    } else if (-ahead > CATCH_UP_S) {  // a stall (the machine busy): slip, not a rush to catch up
      if (extra_lines) printf("stall %.6f %.1f\n", sim_s(&boards[0]), -1e3 * ahead);
      t0 -= ahead;
      slips++;
      slipped_s -= ahead;
      if (-ahead > behind_max) behind_max = -ahead;
    }
    if (duration >= 0 && sim_s(&boards[0]) - sim0 >= duration) break;
  }
  for (int i = 0; i < n_boards; ++i) { close(boards[i].master); close(boards[i].slave); }
  if (sensor)
    fprintf(stderr, "ankle-simavr: %.3f s simulated; %u stalls behind real time (longest %.1f ms, %.1f ms in all); "
            "%llu conversions, %llu STARTs refused by the hung bus\n",
            sim_s(&boards[0]) - sim0, slips, 1e3 * behind_max, 1e3 * slipped_s,
            (unsigned long long)bus.conversions, (unsigned long long)bus.refused_starts);
  if (state == cpu_Crashed) { fprintf(stderr, "ankle-simavr: the firmware crashed\n"); return 1; }
  return 0;
}
