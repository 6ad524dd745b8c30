/* ${prefix}_driver.c: runs ${prefix} (${description}) on recorded measurements.
 *
 *   ${prefix}_driver [FILE]
 *       each line of FILE (or stdin) "gap speed current" is one sample: prints the voltage;
 *       a line "reset DIRECTION NUT" (+1 normal, -1 reverse; the nut position, m) starts a throw.
 *   ${prefix}_driver --time FILE [--period S] [--paced] [--out VOLTS] [--times TIMES] [--realtime]
 *       replays FILE (after one untimed pass over its first throw), timing every step with the
 *       monotonic clock and this thread's CPU clock; prints a JSON summary: steps, failed_steps (a
 *       non-zero status: a sample not trusted, or not evaluated), median, p99 and
 *       maximum wall and CPU time (us), deadline misses (steps longer than the period, default
 *       ${period_s} s) and steps over 2 ms. --out writes the voltages, one per line, --times each
 *       step's wall and CPU time (s). --paced releases each step at the start of its period
 *       (absolute sleeps on the monotonic clock), as a control loop does, instead of back to back;
 *       the wall time is then the response time from the release (wake-up latency included).
 *       --realtime asks for locked memory and SCHED_FIFO (reported in the summary whether granted);
 *       back to back, a SCHED_FIFO thread that never sleeps is throttled by the kernel (by default
 *       50 ms in every second), so use it with --paced.
 *
 * Build: cc -std=c99 -O2 -o ${prefix}_driver ${prefix}_driver.c ${prefix}.c ${prefix}_eval.c -lm
 */
#define _POSIX_C_SOURCE 199309L
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include "${prefix}.h"

typedef struct { double y[3]; int reset; } sample;   /* a reset carries (direction, nut) in y */

static void sleep_until(double t) {
    struct timespec ts;
    ts.tv_sec = (time_t)t;
    ts.tv_nsec = (long)((t - (double)ts.tv_sec) * 1e9);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0) {}
}

static double seconds(clockid_t clock) {
    struct timespec ts;
    clock_gettime(clock, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int compare(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static sample *read_samples(FILE *in, long *n) {
    long cap = 1024;
    sample *s = malloc(cap * sizeof *s);
    char line[256];
    *n = 0;
    while (s && fgets(line, sizeof line, in)) {
        if (*n == cap) {
            sample *grown = realloc(s, 2 * cap * sizeof *s);
            if (!grown) { free(s); return NULL; }
            s = grown;
            cap *= 2;
        }
        if (strncmp(line, "reset", 5) == 0) {
            s[*n].reset = 1;
            s[*n].y[0] = 1.0;
            s[*n].y[1] = 0.0;
            sscanf(line + 5, "%lf %lf", &s[*n].y[0], &s[*n].y[1]);
        } else if (sscanf(line, "%lf %lf %lf", &s[*n].y[0], &s[*n].y[1], &s[*n].y[2]) == 3) {
            s[*n].reset = 0;
        } else {
            continue;
        }
        ++*n;
    }
    return s;
}

static void quantiles(double *x, long n, double *median, double *p99, double *max) {
    qsort(x, (size_t)n, sizeof *x, compare);
    *median = n ? (n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2])) : 0.0;
    *p99 = n ? x[(long)(0.99 * (double)(n - 1))] : 0.0;
    *max = n ? x[n - 1] : 0.0;
}

static int run_plain(FILE *in) {
    long n, i;
    sample *s = read_samples(in, &n);
    if (!s) return 1;
    for (i = 0; i < n; ++i) {
        if (s[i].reset) { ${prefix}_reset(s[i].y[0], s[i].y[1]); continue; }
        printf("%.17g\n", ${prefix}_step(s[i].y));
    }
    free(s);
    return 0;
}

static int write_columns(const char *path, const double *a, const double *b, long n) {
    long i;
    FILE *out = fopen(path, "w");
    if (!out) return 1;
    for (i = 0; i < n; ++i) {
        if (b) fprintf(out, "%.9g %.9g\n", a[i], b[i]);
        else fprintf(out, "%.17g\n", a[i]);
    }
    fclose(out);
    return 0;
}

static int run_timed(FILE *in, double period, const char *out_path, const char *times_path, int realtime,
                     int paced) {
    long n, i, steps = 0, misses = 0, over_2ms = 0, failed = 0;
    double *wall, *cpu, *volts, med, p99, mx, cmed, cp99, cmx, release;
    int locked = 0, fifo = 0;
    sample *s = read_samples(in, &n);
    if (!s) return 1;
    wall = malloc((size_t)(n + 1) * sizeof *wall);
    cpu = malloc((size_t)(n + 1) * sizeof *cpu);
    volts = malloc((size_t)(n + 1) * sizeof *volts);
    if (!wall || !cpu || !volts) return 1;
    if (realtime) {
        struct sched_param sp;
        locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
        sp.sched_priority = sched_get_priority_max(SCHED_FIFO) - 1;
        fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    }
    for (i = 0; i < n && !(s[i].reset && i > 0); ++i)   /* warm-up: the first throw, untimed */
        if (s[i].reset) ${prefix}_reset(s[i].y[0], s[i].y[1]);
        else ${prefix}_step(s[i].y);
    ${prefix}_reset(1.0, ${macro}_RESTING_NUT_NORMAL);   /* for a file that does not start with a reset */
    release = seconds(CLOCK_MONOTONIC) + period;
    for (i = 0; i < n; ++i) {
        double t0, c0, v;
        if (s[i].reset) { ${prefix}_reset(s[i].y[0], s[i].y[1]); continue; }
        t0 = seconds(CLOCK_MONOTONIC);
        if (paced) {   /* the response time, from the scheduled release: wake-up latency included */
            sleep_until(release);
            t0 = release;
            release += period;
        }
        c0 = seconds(CLOCK_THREAD_CPUTIME_ID);
        v = ${prefix}_step(s[i].y);
        cpu[steps] = seconds(CLOCK_THREAD_CPUTIME_ID) - c0;
        wall[steps] = seconds(CLOCK_MONOTONIC) - t0;
        failed += ${prefix}_status() != 0;
        misses += wall[steps] > period;
        over_2ms += wall[steps] > 2e-3;
        volts[steps++] = v;
    }
    if (out_path && write_columns(out_path, volts, NULL, steps)) return 1;
    if (times_path && write_columns(times_path, wall, cpu, steps)) return 1;
    quantiles(wall, steps, &med, &p99, &mx);
    quantiles(cpu, steps, &cmed, &cp99, &cmx);
    printf("{\"controller\": \"${prefix}\", \"steps\": %ld, \"failed_steps\": %ld, \"period_s\": %g, "
           "\"wall_us_median\": %.2f, \"wall_us_p99\": %.2f, \"wall_us_max\": %.2f, "
           "\"cpu_us_median\": %.2f, \"cpu_us_p99\": %.2f, \"cpu_us_max\": %.2f, "
           "\"deadline_misses\": %ld, \"steps_over_2ms\": %ld, \"paced\": %s, \"memory_locked\": %s, "
           "\"sched_fifo\": %s}\n",
           steps, failed, period, 1e6 * med, 1e6 * p99, 1e6 * mx, 1e6 * cmed, 1e6 * cp99, 1e6 * cmx,
           misses, over_2ms, paced ? "true" : "false", locked ? "true" : "false", fifo ? "true" : "false");
    free(s); free(wall); free(cpu); free(volts);
    return 0;
}

int main(int argc, char **argv) {
    const char *path = NULL, *out_path = NULL, *times_path = NULL;
    double period = ${macro}_PERIOD_S;
    int timed = 0, realtime = 0, paced = 0, i, code;
    FILE *in = stdin;
    for (i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--time") == 0) timed = 1;
        else if (strcmp(argv[i], "--realtime") == 0) realtime = 1;
        else if (strcmp(argv[i], "--paced") == 0) paced = 1;
        else if (strcmp(argv[i], "--period") == 0 && i + 1 < argc) period = atof(argv[++i]);
        else if (strcmp(argv[i], "--out") == 0 && i + 1 < argc) out_path = argv[++i];
        else if (strcmp(argv[i], "--times") == 0 && i + 1 < argc) times_path = argv[++i];
        else if (argv[i][0] == '-' && argv[i][1] == '-') {
            fprintf(stderr, "usage: %s [--time [--period S] [--paced] [--out VOLTS] [--times TIMES] [--realtime]] [FILE]\n", argv[0]);
            return 2;
        } else path = argv[i];
    }
    if (path && !(in = fopen(path, "r"))) { fprintf(stderr, "cannot read %s\n", path); return 2; }
    if (${prefix}_init() != 0) { fprintf(stderr, "${prefix}_init failed\n"); return 3; }
    code = timed ? run_timed(in, period, out_path, times_path, realtime, paced) : run_plain(in);
    if (in != stdin) fclose(in);
    return code;
}
