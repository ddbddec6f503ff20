// Firmware in the loop: runs a real ATmega328P .elf (the servo receiver) in simavr, in real
// time, with its UART0 bridged to a pseudo-terminal that pyserial opens like a USB serial port,
// and measures the servo pin's pulses from the simulated GPIO.
//
//   ankle-simavr FIRMWARE.elf [--port PORT-LETTER PIN] [--duration SIM_S]
//
// stdout, one line each, flushed:
//   {"servo_port": "/dev/pts/N", "mcu": "atmega328p", "f_cpu": 16000000}   once the board runs
//   pulse RISE_S WIDTH_US       every high pulse on the pin (simulated time, from the cycle count)
//   in TIME_S BYTES             bytes handed to the simulated UART (simulated time)
// The pty's slave stays open here, so a client may close and reopen it (as after a replug).
// SIGINT/SIGTERM, or the end of its parent process, end it (exit 0); a crashed firmware exits 1.
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <sys/prctl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

static volatile sig_atomic_t stopping = 0;
static void on_signal(int sig) { (void)sig; stopping = 1; }

static avr_t* avr;
static int master = -1;
static int xon = 1;                 // the simulated UART's input FIFO has room
static uint8_t inbuf[4096];
static size_t in_len = 0, in_done = 0;
static uint8_t outbuf[4096];
static size_t out_len = 0;
static avr_cycle_count_t rise_cycle = 0;
static int pin_high = 0;

static double sim_s(avr_cycle_count_t cycle) { return (double)cycle / avr->frequency; }

static void on_uart_out(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  if (out_len < sizeof outbuf) outbuf[out_len++] = (uint8_t)value;
}
static void on_xon(struct avr_irq_t* irq, uint32_t value, void* param) { (void)irq; (void)value; (void)param; xon = 1; }
static void on_xoff(struct avr_irq_t* irq, uint32_t value, void* param) { (void)irq; (void)value; (void)param; xon = 0; }

static void on_pin(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)param;
  int high = value != 0;
  if (high == pin_high) return;
  pin_high = high;
  if (high) {
    rise_cycle = avr->cycle;
  } else if (rise_cycle) {
    printf("pulse %.6f %.3f\n", sim_s(rise_cycle), 1e6 * (double)(avr->cycle - rise_cycle) / avr->frequency);
    fflush(stdout);
  }
}

static double wall_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

// Move bytes between the pty and the simulated UART (never blocks).
static void bridge(avr_irq_t* uart_in) {
  if (in_done == in_len) {
    ssize_t n = read(master, inbuf, sizeof inbuf);
    in_len = n > 0 ? (size_t)n : 0;
    in_done = 0;
    if (n > 0) { printf("in %.6f %zd\n", sim_s(avr->cycle), n); fflush(stdout); }
  }
  while (xon && in_done < in_len) avr_raise_irq(uart_in, inbuf[in_done++]);
  if (out_len) {
    ssize_t n = write(master, outbuf, out_len);
    if (n > 0) { memmove(outbuf, outbuf + n, out_len - (size_t)n); out_len -= (size_t)n; }
    else if (n < 0 && errno != EAGAIN) out_len = 0;  // nobody reading: lost, as on a real port
  }
}

int main(int argc, char** argv) {
  if (argc < 2) { fprintf(stderr, "usage: ankle-simavr FIRMWARE.elf [--port B 1] [--duration SIM_S]\n"); return 2; }
  char port = 'B';
  int pin = 1;  // Uno pin 9 = PB1 = OC1A
  double duration = -1.0;
  for (int k = 2; k < argc; ++k) {
    if (!strcmp(argv[k], "--port") && k + 2 < argc) { port = argv[k + 1][0]; pin = atoi(argv[k + 2]); k += 2; }
    else if (!strcmp(argv[k], "--duration") && k + 1 < argc) duration = atof(argv[++k]);
    else { fprintf(stderr, "ankle-simavr: unknown argument %s\n", argv[k]); return 2; }
  }
  if (pin < 0 || pin > 7) { fprintf(stderr, "ankle-simavr: --port pin=%d: must be 0..7\n", pin); return 2; }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw) != 0) { fprintf(stderr, "ankle-simavr: cannot read %s\n", argv[1]); return 2; }
  avr = avr_make_mcu_by_name(fw.mmcu[0] ? fw.mmcu : "atmega328p");
  if (!avr) { fprintf(stderr, "ankle-simavr: unknown MCU %s\n", fw.mmcu); return 2; }
  avr_init(avr);
  avr->log = 1;  // warnings and errors only
  avr_load_firmware(avr, &fw);
  avr->frequency = fw.frequency ? fw.frequency : 16000000;  // the Uno's crystal

  uint32_t flags = 0;  // no console echo of the UART: its bytes belong to the pty
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_t* uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), pin), on_pin, NULL);

  int slave;
  char name[256];
  if (openpty(&master, &slave, name, NULL, NULL) != 0) { perror("ankle-simavr: openpty"); return 1; }
  struct termios raw;
  tcgetattr(slave, &raw);
  cfmakeraw(&raw);
  tcsetattr(slave, TCSANOW, &raw);
  fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the process that started it
  signal(SIGPIPE, SIG_IGN);

  // bytes written before the board has booted wait in the pty until the bridge runs
  const avr_cycle_count_t boot = avr->frequency / 50, slice = avr->frequency / 10000;  // 20 ms, 100 us
  printf("{\"servo_port\": \"%s\", \"mcu\": \"%s\", \"f_cpu\": %u}\n", name, avr->mmcu, (unsigned)avr->frequency);
  fflush(stdout);
  while (avr->cycle < boot) avr_run(avr);  // Serial.begin and the timer set-up

  const double t0 = wall_s(), sim0 = sim_s(avr->cycle);
  int state = cpu_Running;
  while (!stopping) {
    avr_cycle_count_t until = avr->cycle + slice;
    while (avr->cycle < until) {
      state = avr_run(avr);
      if (state == cpu_Done || state == cpu_Crashed) break;
    }
    if (state == cpu_Done || state == cpu_Crashed) break;
    bridge(uart_in);
    double ahead = (sim_s(avr->cycle) - sim0) - (wall_s() - t0);  // real time: never run ahead
    if (ahead > 0) {
      struct timespec d = {0, (long)(ahead * 1e9)};
      nanosleep(&d, NULL);
    }
    if (duration >= 0 && sim_s(avr->cycle) - sim0 >= duration) break;
  }
  close(master);
  close(slave);
  if (state == cpu_Crashed) { fprintf(stderr, "ankle-simavr: the firmware crashed\n"); return 1; }
  return 0;
}
