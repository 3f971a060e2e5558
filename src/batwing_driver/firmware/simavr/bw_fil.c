/*
 * Firmware in the loop: runs the real batwing firmware ELF (ATmega328P, 16 MHz) in libsimavr,
 * in real time, with its UART bridged to a pseudo-terminal (its own bridge, in the simulation
 * thread: libsimavrparts' uart_pty drops bytes when its thread falls behind), its
 * current-sense ADC inputs and its crank hall input fed from stdin, and the motor drive it
 * applies (L298N enable PWM and direction pins) reported on stdout. A plant model (Python, the
 * driver's hardware-free rig) closes the loop: it reads "pwm" lines and writes "a"/"h" lines.
 *
 *   bw_fil [--fast] <batwing_fw.elf>
 *
 * stdin, one command per line:
 *   a <up_counts> <down_counts>   ADC inputs A0 / A1 in counts of the 5 V reference (0..1023)
 *   h <0|1>                       hall sensor output on D2 (1 idle, 0 = magnet at the sensor)
 *   k <hz>                        or: a crank turning at hz in simulated time, one 1 ms hall
 *                                 pulse per turn (0 stops); exact even when the host lags
 *   t                             print the simulated time now ("bw time")
 *   u                             unplug: close the pty (the host's open device gets EIO)
 *   r                             replug: a new pty (printed again as "bw pty <path>")
 *   R                             reset the MCU (like the reset pin: the firmware reboots)
 *   B <us>                        an Uno's auto-reset on open (DTR): reset the MCU, then <us> of
 *                                 simulated time in the bootloader (the host's bytes read and
 *                                 dropped, nothing sent), then the sketch starts (reset again)
 *   q                             quit (EOF on stdin quits too)
 * stdout, one event per line, each starting with "bw " (simavr prints a few lines of its own):
 *   bw pty <path>                              the device path (the pty's slave side)
 *   bw pwm <sim_us> <up_permille> <down_permille>  the motor drive changed (sign: direction)
 *   bw stat <sim_us> <wall_us> <tx_bytes> <tx_dropped>   once a second: simulated and wall
 *                                time, bytes the USART sent, bytes dropped (nobody read the pty)
 *   bw time <sim_us>                           answer to "t"
 *   bw reset <sim_us>                          the MCU was reset ("R")
 *   bw boot <sim_us>                           the bootloader ended ("B"): the sketch starts
 *   bw exit <reason>
 * --fast: do not pace the simulation to the wall clock.
 * Pacing never catches up: a simulation that fell more than kMaxLagUs behind the wall clock (a
 *   stalled plant, a loaded host) drops the rest of the lag instead of running faster than real
 *   time to make it up. A real board's clock never jumps ahead of the host's: catching up would
 *   squeeze the host's 100 ms heartbeats into more than the firmware's 300 ms watchdog of
 *   simulated time and trip it on a healthy link. "bw stat" still gives the real wall time.
 * --step-us N: lock-step with a plant: every N us of simulated time print
 *   "bw step <sim_us> <up_permille> <down_permille>" and wait for "s <up> <down> [<hall>]" (ADC
 *   counts and the hall level for the next step), so the plant runs in simulated time exactly.
 * BW_FIL_PROFILE=<file>: write a statistical profile of the program counter at exit, and the
 *   lowest stack pointer seen ("# sp_min", for the stack depth).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include <pty.h>
#include <termios.h>

/* ATmega328P data-space register addresses (datasheet, register summary). */
enum {
  kPORTB = 0x25,
  kPORTD = 0x2B,
  kTCCR2A = 0xB0,
  kOCR2A = 0xB3,
  kOCR2B = 0xB4,
};
enum { kCOM2A1 = 7, kCOM2B1 = 5 };

static const uint32_t kFreq = 16000000UL;
/* the most the simulation may lag the wall clock before the rest of the lag is dropped [us] */
static const uint64_t kMaxLagUs = 5000;

/* ---- UART <-> pty bridge ---- */
static uint8_t g_out[1 << 16]; /* device -> host, 1.5 s at 2 kHz sampling */
static size_t g_out_len = 0;
static uint64_t g_out_dropped = 0;
static uint64_t g_out_total = 0; /* bytes the USART sent */
static uint8_t g_in[4096]; /* host -> device, waiting for the USART to take them */
static size_t g_in_len = 0, g_in_pos = 0;
static int g_xon = 1;

static void uart_out_hook(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  ++g_out_total;
  if (g_out_len < sizeof g_out)
    g_out[g_out_len++] = (uint8_t)value;
  else
    ++g_out_dropped;
}
static void uart_xon_hook(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  g_xon = 1;
}
static void uart_xoff_hook(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  g_xon = 0;
}

/* "B": in the bootloader until this simulated time (0: not). */
static uint64_t g_boot_until_us = 0;

/* Moves bytes between the pty master and the simulated USART (called between slices). */
static void pump_pty(avr_t* avr, int master, avr_irq_t* uart_in) {
  if (master < 0) { /* unplugged: the USART's bytes go nowhere */
    g_out_len = 0;
    return;
  }
  if (g_boot_until_us) { /* the bootloader: reads and drops the host's bytes, sends nothing */
    char drop[256];
    while (read(master, drop, sizeof drop) > 0) {
    }
    g_out_len = 0;
    g_in_len = g_in_pos = 0;
    return;
  }
  while (g_out_len > 0) {
    const ssize_t w = write(master, g_out, g_out_len);
    if (w <= 0) {
      if (w < 0 && errno == EIO) g_out_len = 0; /* no one has the slave open: discard */
      break;
    }
    memmove(g_out, g_out + w, g_out_len - (size_t)w);
    g_out_len -= (size_t)w;
  }
  if (g_in_pos == g_in_len) {
    g_in_pos = 0;
    const ssize_t r = read(master, g_in, sizeof g_in);
    g_in_len = r > 0 ? (size_t)r : 0;
  }
  while (g_xon && g_in_pos < g_in_len) avr_raise_irq(uart_in, g_in[g_in_pos++]);
  (void)avr;
}
/* The pty pair (-1 while unplugged). */
static int g_master = -1, g_slave = -1;

static int open_pty(void) {
  char name[128];
  if (openpty(&g_master, &g_slave, name, NULL, NULL) < 0) {
    fprintf(stderr, "bw_fil: openpty: %s\n", strerror(errno));
    return -1;
  }
  struct termios tio;
  tcgetattr(g_slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(g_slave, TCSANOW, &tio);
  /* The slave stays open here too, so output queues in the pty until the host opens it by
   * name (like a USB serial adapter's buffer) instead of failing with EIO. */
  fcntl(g_master, F_SETFL, fcntl(g_master, F_GETFL) | O_NONBLOCK);
  printf("bw pty %s\n", name);
  fflush(stdout);
  return 0;
}

static void close_pty(void) {
  if (g_master >= 0) close(g_master);
  if (g_slave >= 0) close(g_slave);
  g_master = g_slave = -1;
  g_out_len = 0; /* what was on its way to the host is lost with the cable */
  g_in_len = g_in_pos = 0;
}

/* USART0 flags: binary data, no stdio echo of the UART, and no "poll sleep" (simavr
 * usleep()s on UCSR0A reads while the UART is idle; pacing is done here instead). */
static void set_uart_flags(avr_t* avr) {
  uint32_t uart_flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &uart_flags);
  uart_flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POOL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &uart_flags);
}

static const uint32_t kAdcRefMv = 5000; /* the firmware uses the AVcc reference */
static volatile sig_atomic_t g_stop = 0;

static void on_signal(int sig) {
  (void)sig;
  g_stop = 1;
}

static uint64_t wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000ULL + (uint64_t)ts.tv_nsec / 1000ULL;
}

/* ---- constant-speed crank (the "k" command), timed in simulated cycles ---- */
static double g_crank_hz = 0.0;
static avr_irq_t* g_hall_irq = NULL;

static avr_cycle_count_t hall_release(avr_t* avr, avr_cycle_count_t when, void* param) {
  (void)avr;
  (void)when;
  (void)param;
  avr_raise_irq(g_hall_irq, 1);
  return 0;
}

static avr_cycle_count_t crank_turn(avr_t* avr, avr_cycle_count_t when, void* param) {
  (void)param;
  if (g_crank_hz <= 0.0) return 0;
  avr_raise_irq(g_hall_irq, 0);
  avr_cycle_timer_register_usec(avr, 1000, hall_release, NULL);
  return when + (avr_cycle_count_t)((double)kFreq / g_crank_hz + 0.5);
}

/* Counts -> millivolts such that simavr's (mv * 1023) / 5000 gives back the counts. */
static uint32_t counts_to_mv(long counts) {
  if (counts < 0) counts = 0;
  if (counts > 1023) counts = 1023;
  return (uint32_t)((counts * kAdcRefMv + 1022) / 1023);
}

/* Motor drive in per-mille from the L298N pins: enable PWM (Timer2) and direction. */
static int drive_permille(avr_t* avr, int pwm_on, uint8_t ocr, int en_pin_high, int in_a,
                          int in_b) {
  int mag;
  if (pwm_on)
    mag = (int)((ocr * 1000 + 127) / 255);
  else
    mag = en_pin_high ? 1000 : 0;
  (void)avr;
  if (in_a == in_b) return 0; /* coast (EN low) or brake: no drive */
  return in_a ? mag : -mag;
}

static void read_drive(avr_t* avr, int* up, int* down) {
  const uint8_t tccr2a = avr->data[kTCCR2A];
  const uint8_t portd = avr->data[kPORTD];
  const uint8_t portb = avr->data[kPORTB];
  /* up: EN = D3 (OC2B), IN1 = D4, IN2 = D5; down: EN = D11 (OC2A, PB3), IN3 = D7, IN4 = D8 (PB0) */
  *up = drive_permille(avr, (tccr2a >> kCOM2B1) & 1, avr->data[kOCR2B], (portd >> 3) & 1,
                       (portd >> 4) & 1, (portd >> 5) & 1);
  *down = drive_permille(avr, (tccr2a >> kCOM2A1) & 1, avr->data[kOCR2A], (portb >> 3) & 1,
                         (portd >> 7) & 1, portb & 1);
}

/* Returns 0 to quit, 2 for a lock-step reply ("s"), 1 otherwise. */
static int handle_line(avr_t* avr, const char* line) {
  long a = 0, b = 0, h = -1;
  if (line[0] == 's' && sscanf(line + 1, "%ld %ld %ld", &a, &b, &h) >= 2) {
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0), counts_to_mv(a));
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1), counts_to_mv(b));
    if (h == 0 || h == 1) avr_raise_irq(g_hall_irq, (uint32_t)h);
    return 2;
  }
  if (line[0] == 'a' && sscanf(line + 1, "%ld %ld", &a, &b) == 2) {
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0), counts_to_mv(a));
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1), counts_to_mv(b));
  } else if (line[0] == 'h' && sscanf(line + 1, "%ld", &a) == 1) {
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2), a ? 1 : 0);
  } else if (line[0] == 'k') {
    double hz = 0.0;
    if (sscanf(line + 1, "%lf", &hz) == 1 && hz >= 0.0 && hz <= 100.0) {
      const int was_running = g_crank_hz > 0.0;
      g_crank_hz = hz;
      if (hz > 0.0 && !was_running)
        avr_cycle_timer_register(avr, (avr_cycle_count_t)((double)kFreq / hz), crank_turn, NULL);
    } else {
      fprintf(stderr, "bw_fil: bad crank frequency in '%s'\n", line);
    }
  } else if (line[0] == 't') {
    printf("bw time %llu\n", (unsigned long long)(avr->cycle / (kFreq / 1000000UL)));
    fflush(stdout);
  } else if (line[0] == 'u') {
    close_pty();
  } else if (line[0] == 'r') {
    if (g_master < 0 && open_pty() != 0) return 0;
  } else if (line[0] == 'R') {
    avr_reset(avr);
    set_uart_flags(avr);
    printf("bw reset %llu\n", (unsigned long long)(avr->cycle / (kFreq / 1000000UL)));
    fflush(stdout);
  } else if (line[0] == 'B' && sscanf(line + 1, "%ld", &a) == 1 && a >= 0) {
    avr_reset(avr);
    set_uart_flags(avr);
    g_boot_until_us = avr->cycle / (kFreq / 1000000UL) + (uint64_t)a;
    if (!g_boot_until_us) g_boot_until_us = 1;
  } else if (line[0] == 'q') {
    return 0;
  } else if (line[0] != '\0') {
    fprintf(stderr, "bw_fil: ignoring bad command line '%s'\n", line);
  }
  return 1;
}

int main(int argc, char** argv) {
  int fast = 0;
  const char* elf = NULL;
  long step_us = 0;
  for (int i = 1; i < argc; ++i) {
    if (strcmp(argv[i], "--fast") == 0)
      fast = 1;
    else if (strcmp(argv[i], "--step-us") == 0 && i + 1 < argc)
      step_us = atol(argv[++i]);
    else
      elf = argv[i];
  }
  if (!elf || step_us < 0 || step_us > 100000) {
    fprintf(stderr, "usage: %s [--fast] [--step-us N] <firmware.elf>\n", argv[0]);
    return 2;
  }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw) != 0) {
    fprintf(stderr, "bw_fil: cannot read firmware %s\n", elf);
    return 2;
  }
  strcpy(fw.mmcu, "atmega328p");
  fw.frequency = kFreq;
  avr_t* avr = avr_make_mcu_by_name(fw.mmcu);
  if (!avr) {
    fprintf(stderr, "bw_fil: simavr has no atmega328p\n");
    return 2;
  }
  avr_init(avr);
  avr_load_firmware(avr, &fw);
  avr->frequency = kFreq;
  avr->vcc = avr->avcc = avr->aref = kAdcRefMv;
  avr->log = LOG_ERROR;

  g_hall_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);
  /* Idle inputs: hall high (pull-up, no magnet), currents 0. */
  avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2), 1);
  avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0), 0);
  avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1), 0);

  set_uart_flags(avr);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          uart_out_hook, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          uart_xon_hook, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          uart_xoff_hook, NULL);
  avr_irq_t* uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  if (open_pty() != 0) return 2;

  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGPIPE, SIG_IGN);
  fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);

  /* BW_FIL_PROFILE=<file>: sample the program counter every ~97 cycles; written at exit as
   * "<byte address hex> <count>" lines (batwing_rig.fil_profile maps them to functions). */
  const char* prof_path = getenv("BW_FIL_PROFILE");
  uint32_t* prof_hist = prof_path ? calloc(0x4000, sizeof(uint32_t)) : NULL;
  avr_cycle_count_t prof_next = 0;
  uint16_t prof_sp_min = 0xFFFF;

  char line[256];
  size_t line_len = 0;
  int last_up = 0x7FFFFFFF, last_down = 0x7FFFFFFF;
  /* 1 ms of simulated time per slice, or the lock-step period */
  const uint64_t step = step_us > 0 ? (uint64_t)step_us * (kFreq / 1000000UL) : kFreq / 1000;
  const uint64_t t0 = wall_us();
  uint64_t lost_us = 0; /* wall time the simulation fell behind and did not make up */
  uint64_t next_stat_us = 1000000ULL;
  const char* reason = "quit";
  int state = cpu_Running;
  for (;;) {
    if (g_stop) {
      reason = "signal";
      break;
    }
    const avr_cycle_count_t target = avr->cycle + step;
    while (avr->cycle < target) {
      state = avr_run(avr);
      if (state == cpu_Done || state == cpu_Crashed) break;
      if (prof_hist) { /* lowest stack pointer seen: the stack's depth */
        const uint16_t sp = (uint16_t)(avr->data[0x5D] | (avr->data[0x5E] << 8));
        if (sp < prof_sp_min) prof_sp_min = sp;
      }
      if (prof_hist && avr->cycle >= prof_next) { /* statistical PC profile */
        prof_hist[(avr->pc >> 1) & 0x3FFF]++;
        prof_next = avr->cycle + 97;
      }
    }
    if (state == cpu_Done || state == cpu_Crashed) {
      reason = state == cpu_Crashed ? "crashed" : "done";
      break;
    }
    pump_pty(avr, g_master, uart_in);
    const uint64_t sim_us = avr->cycle / (kFreq / 1000000UL);
    if (g_boot_until_us && sim_us >= g_boot_until_us) { /* the sketch starts */
      g_boot_until_us = 0;
      avr_reset(avr);
      set_uart_flags(avr);
      printf("bw boot %llu\n", (unsigned long long)sim_us);
      fflush(stdout);
    }
    int up, down;
    read_drive(avr, &up, &down);
    /* Lock-step: hand the plant this step's time and drive, wait for its inputs ("s"). */
    int waiting = 0;
    if (step_us > 0) {
      printf("bw step %llu %d %d\n", (unsigned long long)sim_us, up, down);
      fflush(stdout);
      waiting = 1;
    }
    /* commands from the plant */
    int quit = 0;
    for (;;) {
      char c;
      const ssize_t r = read(STDIN_FILENO, &c, 1);
      if (r == 0) {
        quit = 1; /* EOF */
        reason = "eof";
        break;
      }
      if (r < 0) {
        if (!waiting || g_stop) break; /* EAGAIN: nothing more now */
        struct pollfd pfd = {STDIN_FILENO, POLLIN, 0};
        poll(&pfd, 1, 100);
        continue;
      }
      if (c == '\n') {
        line[line_len] = '\0';
        line_len = 0;
        const int h = handle_line(avr, line);
        if (h == 0) {
          quit = 1;
          break;
        }
        if (h == 2) waiting = 0;
      } else if (line_len + 1 < sizeof line) {
        line[line_len++] = c;
      }
    }
    if (quit) break;
    if (up != last_up || down != last_down) {
      printf("bw pwm %llu %d %d\n", (unsigned long long)sim_us, up, down);
      fflush(stdout);
      last_up = up;
      last_down = down;
    }
    const uint64_t w = wall_us() - t0;
    if (sim_us >= next_stat_us) {
      printf("bw stat %llu %llu %llu %llu\n", (unsigned long long)sim_us,
             (unsigned long long)w, (unsigned long long)g_out_total,
             (unsigned long long)g_out_dropped);
      fflush(stdout);
      next_stat_us += 1000000ULL;
    }
    if (!fast) {
      const uint64_t paced = w - lost_us; /* the wall clock the simulation keeps pace with */
      if (sim_us + kMaxLagUs < paced)
        lost_us += paced - sim_us - kMaxLagUs; /* behind: never run faster to catch up */
      else if (sim_us > paced + 200)
        usleep((useconds_t)(sim_us - paced));
    }
  }
  if (prof_hist) {
    FILE* f = fopen(prof_path, "w");
    if (f) {
      fprintf(f, "# sp_min %04x\n", prof_sp_min); /* RAMEND is 0x08ff */
      for (int i = 0; i < 0x4000; ++i)
        if (prof_hist[i]) fprintf(f, "%05x %u\n", i * 2, prof_hist[i]);
      fclose(f);
    }
    free(prof_hist);
  }
  printf("bw exit %s\n", reason);
  fflush(stdout);
  pump_pty(avr, g_master, uart_in);
  close_pty();
  return state == cpu_Crashed ? 1 : 0;
}
