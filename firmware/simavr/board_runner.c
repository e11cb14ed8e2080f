/* board_runner: the imitbot firmware on a simulated ATmega2560 (16 MHz) with UART0 on a pty.
 *
 * usage: board_runner [--realtime] [--stall-log PATH] [--link PATH] [--encoder-hz LEFT,RIGHT] firmware.elf
 *
 * Prints "pty: /dev/pts/N" on stdout once the board runs; a host opens that path with pyserial
 * exactly as it would open /dev/ttyACM0. --realtime paces simulated time to the wall clock
 * (simavr otherwise runs several times faster, and a 250 ms watchdog would fire early).
 * --link makes PATH a symlink to the pty. --encoder-hz feeds square waves of those frequencies to
 * the encoder pins (PE4 = D2 left, PE5 = D3 right). --stall-log appends one line per stall of the
 * host (the simulation fell behind the wall clock and slipped, see below): "START END" in seconds of
 * CLOCK_MONOTONIC, the clock Python's time.monotonic() reads, so a test can tell which of its
 * timings overlapped one. SIGINT/SIGTERM stop it and print a one-line
 * summary of simulated versus wall time on stderr.
 */
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include "sim_time.h"
#include "uart_pty.h"

#define MCU "atmega2560"
#define FREQ 16000000UL
#define PACE_EVERY 2048         /* instructions between wall-clock checks (~0.2 ms simulated) */
#define AHEAD_SLEEP_NS 200000L  /* sleep when the simulation is this far ahead of the wall clock */
#define SLIP_NS 5000000L        /* further behind than this (host busy), the simulation slips; less, it catches up */

static volatile sig_atomic_t stop_requested;
static uart_pty_t uart;

typedef struct {
    avr_irq_t *pin;
    avr_cycle_count_t half_period;
    int level;
} encoder_t;

static encoder_t encoders[2];

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static uint64_t wall_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

static avr_cycle_count_t encoder_edge(avr_t *avr, avr_cycle_count_t when, void *param)
{
    encoder_t *e = param;
    (void)avr;
    e->level = !e->level;
    avr_raise_irq(e->pin, (uint32_t)e->level);
    return when + e->half_period;
}

static void start_encoder(avr_t *avr, encoder_t *e, int bit, double hz)
{
    if (hz <= 0)
        return;
    e->pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('E'), bit);
    e->half_period = (avr_cycle_count_t)(FREQ / (2.0 * hz));
    if (e->half_period == 0)
        e->half_period = 1;
    avr_cycle_timer_register(avr, e->half_period, encoder_edge, e);
}

/* simavr's default sleep callback usleep()s through every AVR sleep; its oversleeps add up and it
 * cannot catch up. Sleep is skipped here, and --realtime paces against absolute wall time instead. */
static void skip_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
}

static void usage(const char *argv0)
{
    fprintf(stderr, "usage: %s [--realtime] [--stall-log PATH] [--link PATH] [--encoder-hz L,R] firmware.elf\n",
            argv0);
    exit(2);
}

int main(int argc, char **argv)
{
    int realtime = 0;
    const char *link_path = NULL, *elf_path = NULL, *stall_path = NULL;
    double enc_hz[2] = {0, 0};
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--realtime"))
            realtime = 1;
        else if (!strcmp(argv[i], "--stall-log") && i + 1 < argc)
            stall_path = argv[++i];
        else if (!strcmp(argv[i], "--link") && i + 1 < argc)
            link_path = argv[++i];
        else if (!strcmp(argv[i], "--encoder-hz") && i + 1 < argc) {
            if (sscanf(argv[++i], "%lf,%lf", &enc_hz[0], &enc_hz[1]) != 2)
                usage(argv[0]);
        } else if (argv[i][0] == '-' || elf_path)
            usage(argv[0]);
        else
            elf_path = argv[i];
    }
    if (!elf_path)
        usage(argv[0]);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf_path, &fw) != 0) {
        fprintf(stderr, "board_runner: cannot read firmware %s\n", elf_path);
        return 1;
    }
    /* The Arduino build carries no .mmcu section; name the chip and clock here. */
    strcpy(fw.mmcu, MCU);
    fw.frequency = FREQ;
    avr_t *avr = avr_make_mcu_by_name(MCU);
    if (!avr) {
        fprintf(stderr, "board_runner: simavr does not know %s\n", MCU);
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = FREQ;
    avr->log = LOG_WARNING;
    avr->sleep = skip_sleep;

    uart_pty_init(avr, &uart);
    uart_pty_connect(&uart, '0');
    if (link_path) {
        unlink(link_path);
        if (symlink(uart.pty.slavename, link_path) != 0) {
            fprintf(stderr, "board_runner: cannot link %s: %s\n", link_path, strerror(errno));
            return 1;
        }
    }
    start_encoder(avr, &encoders[0], 4, enc_hz[0]);
    start_encoder(avr, &encoders[1], 5, enc_hz[1]);

    FILE *stall_log = NULL;
    if (stall_path && !(stall_log = fopen(stall_path, "a"))) {
        fprintf(stderr, "board_runner: cannot write %s: %s\n", stall_path, strerror(errno));
        return 1;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    printf("pty: %s\n", uart.pty.slavename);
    fflush(stdout);

    uint64_t start = wall_ns();
    int64_t max_lag_ns = 0, slipped_ns = 0;
    long slips = 0;
    int state = cpu_Running;
    while (!stop_requested && state != cpu_Done && state != cpu_Crashed) {
        for (int i = 0; i < PACE_EVERY && state != cpu_Done && state != cpu_Crashed; i++)
            state = avr_run(avr);
        if (!realtime)
            continue;
        int64_t ahead = (int64_t)avr_cycles_to_nsec(avr, avr->cycle) - (int64_t)(wall_ns() - start);
        if (ahead > AHEAD_SLEEP_NS) {
            struct timespec ts = {ahead / 1000000000L, ahead % 1000000000L};
            nanosleep(&ts, NULL);
        } else if (-ahead > SLIP_NS) {
            /* Never catch up by running faster than real time: that would squeeze simulated
             * intervals (a 250 ms watchdog would fire early in wall time). Move the origin instead,
             * so a busy host can only make the board late, never early. */
            start += (uint64_t)(-ahead);
            if (stall_log) {
                uint64_t now = wall_ns();
                fprintf(stall_log, "%.6f %.6f\n", (now + ahead) / 1e9, now / 1e9);
                fflush(stall_log);
            }
            slipped_ns += -ahead;
            slips++;
            if (-ahead > max_lag_ns)
                max_lag_ns = -ahead;
        }
    }
    double sim_s = avr_cycles_to_nsec(avr, avr->cycle) / 1e9;
    double wall_s = (wall_ns() - start + (uint64_t)slipped_ns) / 1e9;
    fprintf(stderr, "board_runner: %.3f s simulated in %.3f s wall (%.2fx real time)%s", sim_s, wall_s,
            wall_s > 0 ? sim_s / wall_s : 0.0, realtime ? "" : "\n");
    if (realtime)
        fprintf(stderr, ", realtime, slipped %.1f ms in %ld stalls (longest %.1f ms)\n", slipped_ns / 1e6, slips,
                max_lag_ns / 1e6);
    if (state == cpu_Crashed)
        fprintf(stderr, "board_runner: the firmware crashed\n");
    /* No uart_pty_stop(): in simavr 1.6 it can block forever joining the pty thread; exiting
     * closes the pty and ends that thread anyway. */
    if (link_path)
        unlink(link_path);
    return state == cpu_Crashed ? 1 : 0;
}
