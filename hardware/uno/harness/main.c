/*
 * uno-harness: runs the rig's firmware ELF in simavr on a simulated board, paced to wall
 * time, and serves its UART on a pseudo-terminal that the console's RigDriver opens.
 *
 *   uno-harness FIRMWARE.elf [--pty-file PATH] [--trace PATH] [--seed N] [--speed X]
 *               [--leak-per-s X] [--vent-time-constant-s X] [--noise-kpa X]
 *               [--backlash-mm X] [--stage-start-mm X]
 *
 * It prints "@pty <path>" (and writes the path to --pty-file), then reads control lines on
 * stdin and answers each with one line starting with '@':
 *   reset              a reset / brown-out: the MCU restarts, EEPROM and the plant stay
 *   sensor <i> fail|ok chamber i's sensor output reads 0 V (open wire) / works again
 *   hang               stops the control loop's timer (a firmware hang); answers 40 ms
 *                      of simulated time later, once the stall guard has tripped
 *   switch pressed|open|free  the home switch stuck (a broken wire reads pressed) / free
 *   state              simulated time, pressures, valves, stage, switch, resets
 *   stats              control-loop period and busy time since start, untouched RAM
 *   quit
 * --trace writes t_s,p1_kpa,p2_kpa,valve1_open,valve2_open,carriage_mm every 10 ms of
 * simulated time. The defaults of the physics options are hardware/data/default_plant.json
 * and hardware.stage.StageConfig; hardware/simavr.py passes the plant config's values.
 * simavr is GPL-3.0-or-later; this program uses its public headers and libraries.
 */
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>

#include "board.h"
#include "link.h"

#define SLICE_CYCLES 800          /* 50 us: link and plant service interval */
#define CONTROL_POLL_CYCLES 16000 /* 1 ms: stdin, trace and pacing interval */
#define TRACE_PERIOD_S 0.01
#define BOOT_S 0.05 /* simulated time the firmware runs before the pty is announced */
#define HANG_ANSWER_S 0.04 /* past the firmware's 30 ms stall guard, long before its 250 ms
                              hardware watchdog */
#define TIMER1_TCCR1B_ADDR 0x81
#define STACK_PAINT 0xC5 /* hardware/uno/firmware/main.c */

typedef struct {
    const char *firmware;
    const char *pty_file;
    const char *trace;
    uint64_t seed;
    double speed;
    double start_mm, backlash_mm;
    chamber_params_t chamber;
} options_t;

static volatile sig_atomic_t quit;

static void on_signal(int signal_number)
{
    (void)signal_number;
    quit = 1;
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long; /* the main loop paces simulated time to wall time */
}

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static void usage(void)
{
    fprintf(stderr, "usage: uno-harness FIRMWARE.elf [--pty-file PATH] [--trace PATH] "
                    "[--seed N] [--speed X] [--leak-per-s X] [--vent-time-constant-s X] "
                    "[--noise-kpa X] [--backlash-mm X] [--stage-start-mm X]\n");
    exit(2);
}

static double number(const char *text, const char *option)
{
    char *end;
    double value = strtod(text, &end);
    if (*text == '\0' || *end != '\0' || !isfinite(value)) {
        fprintf(stderr, "uno-harness: %s needs a number, got '%s'\n", option, text);
        exit(2);
    }
    return value;
}

static options_t parse_options(int argc, char **argv)
{
    options_t o = {.speed = 1.0, .backlash_mm = 0.1,
                   .chamber = {.leak_per_s = 0.02, .vent_time_constant_s = 0.08,
                               .noise_sigma_kpa = 0.15}};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (a[0] != '-') {
            if (o.firmware)
                usage();
            o.firmware = a;
            continue;
        }
        if (i + 1 >= argc)
            usage();
        const char *v = argv[++i];
        if (!strcmp(a, "--pty-file"))
            o.pty_file = v;
        else if (!strcmp(a, "--trace"))
            o.trace = v;
        else if (!strcmp(a, "--seed"))
            o.seed = (uint64_t)number(v, a);
        else if (!strcmp(a, "--speed"))
            o.speed = number(v, a);
        else if (!strcmp(a, "--leak-per-s"))
            o.chamber.leak_per_s = number(v, a);
        else if (!strcmp(a, "--vent-time-constant-s"))
            o.chamber.vent_time_constant_s = number(v, a);
        else if (!strcmp(a, "--noise-kpa"))
            o.chamber.noise_sigma_kpa = number(v, a);
        else if (!strcmp(a, "--backlash-mm"))
            o.backlash_mm = number(v, a);
        else if (!strcmp(a, "--stage-start-mm"))
            o.start_mm = number(v, a);
        else
            usage();
    }
    if (!o.firmware || o.speed <= 0.0 || o.chamber.vent_time_constant_s <= 0.0)
        usage();
    return o;
}

static void write_pty_file(const char *path, const char *pty)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    if (!f || fprintf(f, "%s\n", pty) < 0 || fclose(f) || rename(tmp, path)) {
        fprintf(stderr, "uno-harness: cannot write %s: %s\n", path, strerror(errno));
        exit(1);
    }
}

typedef struct {
    avr_t *avr;
    board_t board;
    link_t link;
    uint64_t cycle_base;
    unsigned resets;
    double max_lag_s;
    FILE *trace;
    double next_trace_s;
    uint64_t advanced_to; /* cycle the plant has been advanced to */
    void (*run)(avr_t *avr); /* simavr's run callback while no reset is pending */
    char command[256];
    size_t command_len;
} harness_t;

static double sim_seconds(const harness_t *h)
{
    return (double)board_cycles(&h->board) / h->avr->frequency;
}

/* Writes a register through simavr's own write handler, as the core would. */
static void write_io(avr_t *avr, unsigned addr, uint8_t value)
{
    unsigned io = AVR_DATA_TO_IO(addr);
    if (avr->io[io].w.c)
        avr->io[io].w.c(avr, (avr_io_addr_t)addr, value, avr->io[io].w.param);
    else
        avr->data[addr] = value;
}

static void print_state(harness_t *h)
{
    board_t *b = &h->board;
    printf("@state t_s=%.6f p1_kpa=%.4f p2_kpa=%.4f valve1_open=%d valve2_open=%d "
           "drivers=%d motor_mm=%.4f carriage_mm=%.4f switch=%d pump1_steps=%ld "
           "pump2_steps=%ld resets=%u lag_ms=%.1f dropped=%llu\n",
           sim_seconds(h), b->chambers[0].pressure_kpa, b->chambers[1].pressure_kpa,
           board_valve_open(b, 0), board_valve_open(b, 1), board_drivers_enabled(b),
           stage_model_motor_mm(&b->stage), b->stage.carriage_mm, b->switch_level,
           b->chambers[0].pump_steps, b->chambers[1].pump_steps, h->resets,
           h->max_lag_s * 1e3, (unsigned long long)h->link.dropped);
}

/* The longest run of the firmware's stack paint (main.c): RAM that nothing has touched,
 * the margin between the static data and the deepest the stack has been. */
static unsigned untouched_ram(const avr_t *avr)
{
    unsigned longest = 0, run = 0;
    for (unsigned addr = 0x100; addr <= avr->ramend; addr++) {
        run = avr->data[addr] == STACK_PAINT ? run + 1 : 0;
        if (run > longest)
            longest = run;
    }
    return longest;
}

static void print_stats(harness_t *h)
{
    loop_timing_t *t = &h->board.timing;
    double n = t->periods ? (double)t->periods : 1.0;
    double mean = t->period_sum_us / n;
    double var = t->period_sum_sq_us / n - mean * mean;
    printf("@stats steps=%llu periods=%llu period_mean_us=%.3f period_min_us=%.3f "
           "period_max_us=%.3f period_std_us=%.3f busy_max_us=%.1f stack_free_bytes=%u\n",
           (unsigned long long)t->count, (unsigned long long)t->periods, mean,
           t->period_min_us, t->period_max_us, sqrt(var > 0.0 ? var : 0.0), t->busy_max_us,
           untouched_ram(h->avr));
}

static bool run_slice(harness_t *h);

/* Resets the MCU and answers once the firmware has booted again, so the next request does
 * not reach a UART that is not enabled yet (on a real board those bytes are lost). */
static bool mcu_reset(harness_t *h)
{
    uint64_t before = h->avr->cycle;
    avr_reset(h->avr);
    if (h->avr->cycle < before)
        h->cycle_base += before; /* simavr after 1.6 restarts the cycle count */
    h->resets++;
    board_after_reset(&h->board);
    double booted_s = sim_seconds(h) + BOOT_S;
    while (sim_seconds(h) < booted_s)
        if (!run_slice(h))
            return false;
    return true;
}

static void run_command(harness_t *h, char *line)
{
    char word[32] = "", state[8] = "";
    int chamber = 0;
    if (sscanf(line, "sensor %d %7s", &chamber, state) == 2 && chamber >= 1 &&
        chamber <= RIG_N_CHAMBERS && (!strcmp(state, "fail") || !strcmp(state, "ok"))) {
        h->board.chambers[chamber - 1].sensor_failed = !strcmp(state, "fail");
        printf("@ok sensor %d %s\n", chamber, state);
        return;
    }
    if (sscanf(line, "switch %7s", state) == 1 &&
        (!strcmp(state, "pressed") || !strcmp(state, "open") || !strcmp(state, "free"))) {
        board_stick_switch(&h->board, !strcmp(state, "free") ? -1 : !strcmp(state, "pressed"));
        printf("@ok switch %s\n", state);
        return;
    }
    sscanf(line, "%31s", word);
    if (!strcmp(word, "reset")) {
        if (!mcu_reset(h))
            exit(3);
        printf("@ok reset\n");
    } else if (!strcmp(word, "hang")) {
        write_io(h->avr, TIMER1_TCCR1B_ADDR, 0); /* no clock: the control interrupt stops */
        /* answer once the stall guard has tripped, so the host's next request meets the
         * stalled board, not the running or the already reset one */
        double stalled_s = sim_seconds(h) + HANG_ANSWER_S;
        while (sim_seconds(h) < stalled_s)
            if (!run_slice(h))
                exit(3);
        printf("@ok hang\n");
    } else if (!strcmp(word, "state")) {
        print_state(h);
    } else if (!strcmp(word, "stats")) {
        print_stats(h);
    } else if (!strcmp(word, "quit")) {
        quit = 1;
        printf("@ok quit\n");
    } else {
        printf("@error unknown control command '%s'\n", line);
    }
}

static void poll_stdin(harness_t *h)
{
    struct pollfd p = {.fd = STDIN_FILENO, .events = POLLIN};
    if (h->command_len == SIZE_MAX || poll(&p, 1, 0) <= 0)
        return;
    char buf[256];
    ssize_t n = read(STDIN_FILENO, buf, sizeof buf);
    if (n <= 0) {
        h->command_len = SIZE_MAX; /* stdin closed: keep running, stop reading */
        return;
    }
    for (ssize_t i = 0; i < n; i++) {
        if (buf[i] == '\n') {
            h->command[h->command_len] = '\0';
            run_command(h, h->command);
            h->command_len = 0;
        } else if (h->command_len < sizeof h->command - 1) {
            h->command[h->command_len++] = buf[i];
        }
    }
}

static void write_trace(harness_t *h)
{
    double t = sim_seconds(h);
    if (!h->trace || t < h->next_trace_s)
        return;
    board_t *b = &h->board;
    fprintf(h->trace, "%.4f,%.4f,%.4f,%d,%d,%.4f\n", t, b->chambers[0].pressure_kpa,
            b->chambers[1].pressure_kpa, board_valve_open(b, 0), board_valve_open(b, 1),
            b->stage.carriage_mm);
    h->next_trace_s += TRACE_PERIOD_S;
}

/* Runs the MCU for one slice, then serves the plant and the link; false on a crash. */
static bool run_slice(harness_t *h)
{
    avr_t *avr = h->avr;
    uint64_t slice_end = avr->cycle + SLICE_CYCLES;
    while (avr->cycle < slice_end) {
        uint64_t before = avr->cycle;
        /* simavr 1.6 resets on a watchdog timeout by swapping the run callback for one
         * that calls avr_reset(); later versions reset inside the cycle timers */
        bool reset_pending = avr->run != h->run;
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            printf("@crashed state=%d pc=0x%x\n", state, avr->pc);
            return false;
        }
        if (reset_pending || avr->cycle < before) { /* the hardware watchdog reset the MCU */
            if (avr->cycle < before)
                h->cycle_base += before; /* newer simavr restarts the cycle count */
            h->resets++;
            board_after_reset(&h->board);
            break;
        }
    }
    uint64_t now = board_cycles(&h->board);
    board_advance(&h->board, (double)(now - h->advanced_to) / avr->frequency);
    h->advanced_to = now;
    link_service(&h->link, avr, now);
    return true;
}

static void pace(harness_t *h, double wall_start_s, double speed)
{
    double ahead_s = sim_seconds(h) / speed - (now_s() - wall_start_s);
    if (ahead_s > 1e-3) {
        struct timespec t = {(time_t)ahead_s, (long)((ahead_s - (time_t)ahead_s) * 1e9)};
        nanosleep(&t, NULL);
    } else if (-ahead_s > h->max_lag_s) {
        h->max_lag_s = -ahead_s; /* the host cannot keep up: simulated time runs late */
    }
}

int main(int argc, char **argv)
{
    options_t o = parse_options(argc, argv);
    setvbuf(stdout, NULL, _IOLBF, 0);
    prctl(PR_SET_PDEATHSIG, SIGTERM); /* never outlive the test or script that started us */
    struct sigaction sa = {.sa_handler = on_signal};
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    static harness_t h;
    elf_firmware_t f;
    memset(&f, 0, sizeof f);
    if (elf_read_firmware(o.firmware, &f) != 0) {
        fprintf(stderr, "uno-harness: cannot read %s\n", o.firmware);
        return 1;
    }
    strcpy(f.mmcu, "atmega328p");
    f.frequency = RIG_F_CPU_HZ;
    h.avr = avr_make_mcu_by_name(f.mmcu);
    if (!h.avr || avr_init(h.avr) != 0) {
        fprintf(stderr, "uno-harness: simavr has no atmega328p\n");
        return 1;
    }
    avr_load_firmware(h.avr, &f);
    h.avr->frequency = RIG_F_CPU_HZ;
    h.avr->vcc = h.avr->avcc = h.avr->aref = RIG_SUPPLY_MV;
    h.avr->sleep = no_sleep;
    h.run = h.avr->run;

    h.board.chamber_params = o.chamber;
    stage_model_init(&h.board.stage, o.start_mm, o.backlash_mm);
    board_init(&h.board, h.avr, &h.cycle_base, o.seed);
    const char *pty = link_open(&h.link, h.avr);
    if (o.trace) {
        h.trace = fopen(o.trace, "w");
        if (!h.trace) {
            fprintf(stderr, "uno-harness: cannot write %s: %s\n", o.trace, strerror(errno));
            return 1;
        }
        fprintf(h.trace, "t_s,p1_kpa,p2_kpa,valve1_open,valve2_open,carriage_mm\n");
    }
    /* let the firmware boot (C runtime, UART enabled) before a host may send: bytes
     * that reach a UART not yet enabled are lost, as on a real board */
    while (!quit && sim_seconds(&h) < BOOT_S)
        if (!run_slice(&h))
            return 3;
    if (o.pty_file)
        write_pty_file(o.pty_file, pty);
    printf("@pty %s\n", pty);

    double wall_start_s = now_s() - BOOT_S / o.speed;
    uint64_t next_poll = 0;
    while (!quit) {
        if (!run_slice(&h))
            return 3;
        uint64_t now = board_cycles(&h.board);
        if (now >= next_poll) {
            next_poll = now + CONTROL_POLL_CYCLES;
            poll_stdin(&h);
            write_trace(&h);
            pace(&h, wall_start_s, o.speed);
        }
    }
    if (h.trace)
        fclose(h.trace);
    link_close(&h.link);
    return 0;
}
