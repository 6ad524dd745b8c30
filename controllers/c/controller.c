/* ${prefix}.c: the C API of ${prefix}.h around the generated step ${prefix}_eval (see there). */
#include <string.h>

#include "${prefix}.h"
#include "${prefix}_eval.h"

#define MEMORY_SIZE ${memory_size}
#define N_DIAGNOSTICS_STORED ${n_diagnostics_stored}

/* the controller's memory before switch-on */
static const casadi_real memory0[MEMORY_SIZE] = {
${memory0}
};

static casadi_real memory[2][MEMORY_SIZE];   /* current and next, swapped after each step */
static int current = 0;
static casadi_real diagnostics[N_DIAGNOSTICS_STORED];
static const casadi_real *arg[${sz_arg} + 1];   /* + 1: ISO C has no zero-size arrays */
static casadi_real *res[${sz_res} + 1];
static casadi_int iw[${sz_iw} + 1];
static casadi_real w[${sz_w} + 1];
static int mem = -1;
static int status = 0;

int ${prefix}_init(void) {
    if (mem < 0) {
        ${prefix}_eval_incref();
        mem = ${prefix}_eval_checkout();
        if (mem < 0) return -1;
    }
    ${prefix}_reset();
    return 0;
}

void ${prefix}_reset(void) {
    memcpy(memory[0], memory0, sizeof memory0);
    current = 0;
    status = 0;
}

double ${prefix}_step(const double y[${macro}_N_MEASUREMENTS]) {
    casadi_real voltage = 0.0;
    int next = 1 - current, i;
    arg[0] = y;
    arg[1] = memory[current];
    res[0] = &voltage;
    res[1] = memory[next];
    for (i = 0; i < ${n_diagnostics}; ++i) res[2 + i] = diagnostics + i;
    status = ${prefix}_eval(arg, res, iw, w, mem);
    if (status) return 0.0;
    current = next;
    return voltage;
}

int ${prefix}_status(void) { return status; }

const double *${prefix}_diagnostics(void) { return ${n_diagnostics} ? diagnostics : NULL; }
