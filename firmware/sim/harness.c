/* Runs the leader firmware's ELF in simavr at 16 MHz, in step with the wall clock, with its
 * UART on a pseudo-terminal, and reports the motor voltages it applies.
 *
 *   dmr_avr_harness FIRMWARE.elf [SUPPLY_V]
 *
 * Prints `pty PATH` once (open it as the robot's serial port), then one JSON line per change
 * of the motor outputs: {"t": AVR seconds, "right": V, "left": V}, where V = direction *
 * duty / 255 * supply, from the Timer0 PWM compare values (OC0A right, OC0B left) and the
 * H-bridge direction pins of firmware/dmr_leader/config.h. Stops on SIGTERM / SIGINT.
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_timer.h"
#include "parts/uart_pty.h"
#include "sim_avr.h"
#include "sim_elf.h"

static volatile sig_atomic_t stop = 0;
static avr_t *avr;
static double supply = 6.0;
static uint8_t duty[2];          /* right, left */
static uint8_t in1[2], in2[2];   /* direction inputs, right, left */
static double last[2] = {1e9, 1e9};

static void on_signal(int sig) { (void)sig; stop = 1; }

static void report(void) {
  double v[2];
  for (int i = 0; i < 2; i++) v[i] = (in1[i] && !in2[i] ? 1 : (in2[i] && !in1[i] ? -1 : 0)) * duty[i] / 255.0 * supply;
  if (v[0] == last[0] && v[1] == last[1]) return;
  last[0] = v[0];
  last[1] = v[1];
  printf("{\"t\": %.6f, \"right\": %.4f, \"left\": %.4f}\n", (double)avr->cycle / avr->frequency, v[0], v[1]);
  fflush(stdout);
}

static void on_pwm(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  duty[(intptr_t)param] = (uint8_t)value;
  report();
}

/* param: motor * 2 + (0: IN1, 1: IN2) */
static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  intptr_t p = (intptr_t)param;
  (p & 1 ? in2 : in1)[p >> 1] = value ? 1 : 0;
  report();
}

static void watch_pin(char port, int bit, intptr_t param) {
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit), on_pin, (void *)param);
}

static double wall(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s FIRMWARE.elf [SUPPLY_V]\n", argv[0]);
    return 2;
  }
  if (argc > 2) supply = atof(argv[2]);
  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof firmware);
  if (elf_read_firmware(argv[1], &firmware) != 0) {
    fprintf(stderr, "cannot read %s\n", argv[1]);
    return 2;
  }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) return 2;
  avr_init(avr);
  avr_load_firmware(avr, &firmware);
  avr->frequency = 16000000;
  avr->log = 0;

  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('0'), TIMER_IRQ_OUT_PWM0), on_pwm, (void *)0);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('0'), TIMER_IRQ_OUT_PWM1), on_pwm, (void *)1);
  watch_pin('D', 7, 0); /* right IN1 */
  watch_pin('B', 0, 1); /* right IN2 */
  watch_pin('B', 1, 2); /* left IN1 */
  watch_pin('B', 2, 3); /* left IN2 */

  uart_pty_t pty;
  uart_pty_init(avr, &pty);
  uart_pty_connect(&pty, '0');
  printf("pty %s\n", pty.pty.slavename);
  fflush(stdout);
  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);

  const double start = wall();
  int state = cpu_Running;
  unsigned long n = 0;
  while (!stop && state != cpu_Done && state != cpu_Crashed) {
    state = avr_run(avr);
    if (++n % 2000 == 0) { /* keep AVR time with the wall clock: the firmware's watchdog is in ms */
      double ahead = (double)avr->cycle / avr->frequency - (wall() - start);
      if (ahead > 0.002) {
        struct timespec ts = {0, (long)(ahead * 1e9)};
        nanosleep(&ts, NULL);
      }
    }
  }
  /* no uart_pty_stop(): joining its reader thread can block; exiting closes the pty */
  fflush(stdout);
  _exit(state == cpu_Crashed ? 1 : 0);
}
