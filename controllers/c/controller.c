/* ${prefix}.c: the C API of ${prefix}.h around the generated functions ${prefix}_eval (the step,
   with its measurement checks and fail-safe) and ${prefix}_start (the memory before switch-on), see
   ${prefix}_eval.c. */
#include <string.h>

#include "${prefix}.h"
#include "${prefix}_eval.h"

#define MEMORY_SIZE ${memory_size}
#define N_DIAGNOSTICS_STORED ${n_diagnostics_stored}
#define MAX(a, b) ((a) > (b) ? (a) : (b))
#define SZ_ARG MAX(${prefix}_eval_SZ_ARG, ${prefix}_start_SZ_ARG)
#define SZ_RES MAX(${prefix}_eval_SZ_RES, ${prefix}_start_SZ_RES)
#define SZ_IW MAX(${prefix}_eval_SZ_IW, ${prefix}_start_SZ_IW)
#define SZ_W MAX(${prefix}_eval_SZ_W, ${prefix}_start_SZ_W)

static casadi_real memory[2][MEMORY_SIZE];   /* current and next, swapped after each step */
static int current = 0;
static casadi_real diagnostics[N_DIAGNOSTICS_STORED];
static const casadi_real *arg[SZ_ARG + 1];   /* + 1: ISO C has no zero-size arrays */
static casadi_real *res[SZ_RES + 1];
static casadi_int iw[SZ_IW + 1];
static casadi_real w[SZ_W + 1];
static int mem = -1, mem_start = -1;
static int ready = 0;   /* a valid reset was made */
static int status = ${macro}_STATUS_NOT_EVALUATED;

int ${prefix}_init(void) {
    if (mem < 0) {
        ${prefix}_eval_incref();
        ${prefix}_start_incref();
        mem = ${prefix}_eval_checkout();
        mem_start = ${prefix}_start_checkout();
        if (mem < 0 || mem_start < 0) return -1;
    }
    ${prefix}_reset(1.0, ${macro}_RESTING_NUT_NORMAL);
    return ready ? 0 : -1;
}

void ${prefix}_reset(double direction, double nut) {
    ready = 0;
    status = ${macro}_STATUS_NOT_EVALUATED;
    if (mem < 0 || !(direction == 1.0 || direction == -1.0) || !(nut >= ${macro}_NUT_MIN && nut <= ${macro}_NUT_MAX))
        return;   /* NaN fails every comparison */
    arg[0] = &direction;
    arg[1] = &nut;
    res[0] = memory[0];
    current = 0;
    if (${prefix}_start(arg, res, iw, w, mem_start)) return;
    ready = 1;
    status = 0;
}

double ${prefix}_step(const double y[${macro}_N_MEASUREMENTS]) {
    casadi_real voltage = 0.0, code = 0.0;
    int next = 1 - current;
    if (!ready || !y) {
        status = ${macro}_STATUS_NOT_EVALUATED;
        return 0.0;
    }
    arg[0] = y;
    arg[1] = memory[current];
    res[0] = &voltage;
    res[1] = memory[next];
    res[2] = &code;
${diagnostic_outputs}    if (${prefix}_eval(arg, res, iw, w, mem) || !(voltage >= -${macro}_V_MAX && voltage <= ${macro}_V_MAX)) {
        status = ${macro}_STATUS_NOT_EVALUATED;   /* the memory stays as it was */
        return 0.0;
    }
    current = next;
    status = (int)code;
    return voltage;
}

int ${prefix}_status(void) { return status; }

const double *${prefix}_diagnostics(void) { return ${n_diagnostics} ? diagnostics : NULL; }
