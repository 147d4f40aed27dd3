/*
 * simavr harness of the TCL LED board: an ATmega328P at 16 MHz running the real firmware (.elf), UART0 on a
 * pseudo-terminal, and a timestamped trace of the four LED pins (PB0..PB3 = Arduino pins 8..11).
 *
 *   tcl_leds_sim FIRMWARE.elf [-t TRACE] [-d SECONDS] [-f]
 *     -t TRACE    write "<t_ns> <led 0-3> <level 0/1>" per pin change (t_ns of simulated time since reset)
 *     -d SECONDS  stop after this much simulated time (default: run until SIGINT/SIGTERM)
 *     -f          fast: skip the wall-clock sleeps of the AVR's idle periods (simulated time runs ahead)
 *
 * Prints "pty <path>" once the UART is on its pseudo-terminal, and "end <cycles> <sim_s>" on exit.
 * Without -f an idle AVR waits for the wall clock, so simulated time follows it (as long as simavr keeps up).
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_time.h"
#include "uart_pty.h"

#define N_LED 4

static avr_t *avr;
static FILE *trace;
static volatile sig_atomic_t stop;
static uart_pty_t pty;

static void on_signal(int sig) {
  (void)sig;
  stop = 1;
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  if (trace)
    fprintf(trace, "%llu %d %u\n", (unsigned long long)avr_cycles_to_nsec(avr, avr->cycle), (int)(intptr_t)param,
            value ? 1u : 0u);
}

static void sleep_none(avr_t *a, avr_cycle_count_t how_long) {
  (void)a;
  (void)how_long;
}

static double wall_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static double wall0;

// Real-time pacing against the wall clock since reset: an idle AVR sleeps only while simulated time is ahead,
// so oversleeping (a loaded host) is caught up instead of accumulating as simavr's own usleep does.
static void sleep_paced(avr_t *a, avr_cycle_count_t how_long) {
  double ahead = (a->cycle + how_long) / (double)a->frequency - (wall_s() - wall0);
  if (ahead > 200e-6) usleep((useconds_t)(ahead * 1e6));
}

int main(int argc, char **argv) {
  const char *trace_path = NULL;
  double duration = 0;
  int fast = 0, opt;
  while ((opt = getopt(argc, argv, "t:d:f")) != -1) {
    if (opt == 't') trace_path = optarg;
    else if (opt == 'd') duration = atof(optarg);
    else if (opt == 'f') fast = 1;
    else {
      fprintf(stderr, "usage: %s FIRMWARE.elf [-t TRACE] [-d SECONDS] [-f]\n", argv[0]);
      return 2;
    }
  }
  if (optind >= argc) {
    fprintf(stderr, "usage: %s FIRMWARE.elf [-t TRACE] [-d SECONDS] [-f]\n", argv[0]);
    return 2;
  }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(argv[optind], &fw) != 0) {
    fprintf(stderr, "cannot read firmware %s\n", argv[optind]);
    return 1;
  }
  strcpy(fw.mmcu, "atmega328p");
  fw.frequency = 16000000;  // before loading: millis() assumes F_CPU, and simavr times from this
  avr = avr_make_mcu_by_name(fw.mmcu);
  if (!avr) {
    fprintf(stderr, "simavr has no %s core\n", fw.mmcu);
    return 1;
  }
  avr_init(avr);
  avr->frequency = fw.frequency;
  avr_load_firmware(avr, &fw);
  avr->log = LOG_ERROR;
  avr->sleep = fast ? sleep_none : sleep_paced;

  if (trace_path && !(trace = fopen(trace_path, "w"))) {
    perror(trace_path);
    return 1;
  }
  for (int i = 0; i < N_LED; i++)
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_PIN0 + i), on_pin,
                            (void *)(intptr_t)i);

  uart_pty_init(avr, &pty);
  uart_pty_connect(&pty, '0');
  printf("pty %s\n", pty.pty.slavename);
  fflush(stdout);

  struct sigaction sa;
  memset(&sa, 0, sizeof(sa));
  sa.sa_handler = on_signal;
  sigaction(SIGINT, &sa, NULL);
  sigaction(SIGTERM, &sa, NULL);

  wall0 = wall_s();
  avr_cycle_count_t end = duration > 0 ? (avr_cycle_count_t)(duration * avr->frequency) : 0;
  int state = cpu_Running;
  while (!stop && state != cpu_Done && state != cpu_Crashed && (!end || avr->cycle < end)) state = avr_run(avr);

  // Not uart_pty_stop(): it ends its thread with pthread_kill(SIGINT), which our handler swallows; exiting
  // ends the thread and closes the pty.
  if (trace) fclose(trace);
  printf("end %llu %.6f%s\n", (unsigned long long)avr->cycle, avr->cycle / (double)avr->frequency,
         state == cpu_Crashed ? " crashed" : "");
  fflush(stdout);
  avr_terminate(avr);
  return state == cpu_Crashed ? 1 : 0;
}
