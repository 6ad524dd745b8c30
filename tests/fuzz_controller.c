/* Fuzz an exported controller: hostile and random measurement sequences through its C API.
 *
 *   cc -std=c99 -O2 -DPREFIX=switch_pid -DMACRO=SWITCH_PID -include switch_pid.h fuzz_controller.c \
 *       switch_pid.c switch_pid_eval.c -lm
 *   ./a.out SEQUENCES SEED MAX_LENGTH
 *
 * Each sequence is a reset (a random direction, the resting nut) and 1..MAX_LENGTH samples; a sample
 * is either within the ranges the header declares (uniform, or exactly at a limit) or has hostile
 * components (NaN, +-inf, +-1e308, DBL_MAX, just outside a limit, far outside). After every step:
 *   - the voltage is finite and within +-V_MAX;
 *   - the status holds exactly the range codes of the components this harness made hostile (its own
 *     classification, from the header's limits), never NOT_EVALUATED;
 *   - a sample not trusted holds the previous voltage, and from the BAD_SAMPLE_LIMIT-th in a row on
 *     the step gives exactly 0 V with the FAIL_SAFE code;
 *   - a trusted step's diagnostics are finite.
 * Then the sequence runs again without its untrusted samples: every voltage must be the same, bit for
 * bit (a rejected sample leaves the memory, the EKF's estimate included, as it was).
 * Prints a JSON summary; exit status 1 at the first violation (described on stderr). */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define API(name) CAT(PREFIX, name)
#define C(name) CAT(MACRO, name)
#define MAX_STEPS 256

static uint64_t state;

static uint64_t next_random(void) {   /* splitmix64 */
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static double uniform(double lo, double hi) { return lo + (hi - lo) * (double)(next_random() >> 11) * 0x1p-53; }

static int chance(double p) { return uniform(0.0, 1.0) < p; }

/* a value within [lo, hi]: uniform, or a limit itself, or a tiny (subnormal) number */
static double plausible(double lo, double hi) {
    switch (next_random() % 8) {
        case 0: return lo;
        case 1: return hi;
        case 2: return 5e-324;
        default: return uniform(lo, hi);
    }
}

/* a value outside [lo, hi] or no number at all */
static double hostile(double lo, double hi) {
    double span = hi - lo;
    switch (next_random() % 10) {
        case 0: return NAN;
        case 1: return INFINITY;
        case 2: return -INFINITY;
        case 3: return 1e308;
        case 4: return -1e308;
        case 5: return chance(0.5) ? DBL_MAX : -DBL_MAX;
        case 6: return nextafter(hi, INFINITY);
        case 7: return nextafter(lo, -INFINITY);
        case 8: return hi + span * pow(10.0, uniform(-3.0, 20.0));
        default: return lo - span * pow(10.0, uniform(-3.0, 20.0));
    }
}

static int fail(long sequence, int k, const char *what, double v, int status) {
    fprintf(stderr, "sequence %ld, step %d: %s (voltage %.17g, status %d)\n", sequence, k, what, v, status);
    return 1;
}

int main(int argc, char **argv) {
    static const double lo[3] = {C(_GAP_MIN), -C(_SPEED_MAX), -C(_CURRENT_MAX)};
    static const double hi[3] = {C(_GAP_MAX), C(_SPEED_MAX), C(_CURRENT_MAX)};
    static const int code[3] = {C(_STATUS_GAP), C(_STATUS_SPEED), C(_STATUS_CURRENT)};
    double y[MAX_STEPS][3], kept[MAX_STEPS], direction, nut;
    long sequences, s, steps = 0, hostile_samples = 0, fail_safe_steps = 0, law_rejects = 0, reruns = 0;
    int max_length, length, k, j, n_kept;
    if (argc != 4) return fprintf(stderr, "usage: %s SEQUENCES SEED MAX_LENGTH\n", argv[0]), 2;
    sequences = atol(argv[1]);
    state = (uint64_t)atoll(argv[2]);
    max_length = atoi(argv[3]);
    if (max_length < 1 || max_length > MAX_STEPS) return fprintf(stderr, "MAX_LENGTH in 1..%d\n", MAX_STEPS), 2;
    if (API(_init)() != 0) return fprintf(stderr, "init failed\n"), 1;
    for (s = 0; s < sequences; ++s) {
        double previous = 0.0;
        int streak = 0, expected[MAX_STEPS];
        direction = chance(0.5) ? 1.0 : -1.0;
        nut = direction > 0 ? C(_RESTING_NUT_NORMAL) : C(_RESTING_NUT_REVERSE);
        length = 1 + (int)(next_random() % (uint64_t)max_length);
        for (k = 0; k < length; ++k) {
            int bad = chance(0.4);
            expected[k] = 0;
            for (j = 0; j < 3; ++j) {
                if (bad && chance(0.5)) {
                    y[k][j] = hostile(lo[j], hi[j]);
                    expected[k] |= code[j];
                } else {
                    y[k][j] = plausible(lo[j], hi[j]);
                }
            }
            hostile_samples += expected[k] != 0;
        }
        API(_reset)(direction, nut);
        n_kept = 0;
        for (k = 0; k < length; ++k, ++steps) {
            double v = API(_step)(y[k]);
            int status = API(_status)();
            if (!(isfinite(v) && fabs(v) <= C(_V_MAX))) return fail(s, k, "voltage not within +-V_MAX", v, status);
            if ((status & 7) != expected[k]) return fail(s, k, "range codes differ from the harness's", v, status);
            if (status & C(_STATUS_NOT_EVALUATED)) return fail(s, k, "step not evaluated", v, status);
            law_rejects += (status & C(_STATUS_LAW)) != 0;
            if (status == 0) {
                const double *d = API(_diagnostics)();
                for (j = 0; j < C(_N_DIAGNOSTICS); ++j)
                    if (!isfinite(d[j])) return fail(s, k, "a trusted step's diagnostic is not finite", v, status);
                streak = 0;
                kept[n_kept] = v;
                y[n_kept][0] = y[k][0], y[n_kept][1] = y[k][1], y[n_kept][2] = y[k][2];   /* k >= n_kept */
                ++n_kept;
            } else if (++streak >= C(_BAD_SAMPLE_LIMIT)) {
                if (v != 0.0 || !(status & C(_STATUS_FAIL_SAFE))) return fail(s, k, "no fail-safe 0 V", v, status);
                ++fail_safe_steps;
            } else if (v != previous || (status & C(_STATUS_FAIL_SAFE))) {
                return fail(s, k, "the previous voltage is not held", v, status);
            }
            previous = v;
        }
        API(_reset)(direction, nut);   /* again, the trusted samples alone */
        for (k = 0; k < n_kept; ++k, ++reruns) {
            double v = API(_step)(y[k]);
            if (v != kept[k] || API(_status)() != 0)
                return fail(s, k, "a rejected sample changed a later voltage", v, API(_status)());
        }
    }
    printf("{\"sequences\": %ld, \"steps\": %ld, \"hostile_samples\": %ld, \"fail_safe_steps\": %ld, "
           "\"law_rejects\": %ld, \"rerun_steps\": %ld}\n", sequences, steps, hostile_samples, fail_safe_steps,
           law_rejects, reruns);
    return 0;
}
