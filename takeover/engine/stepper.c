/* The master's tick in C: a plan of standard FMI calls (fmi2SetReal, fmi2GetReal,
 * fmi2DoStep), run in order over the signal vector, one call from Python per plan.
 *
 * takeover/engine/stepper.py builds the plan from the same objects the Python loop uses (the
 * FMUs' function pointers, components, value references, the signal vector and the staging
 * buffers) and maps a failing call back to its FMU; see docs/master.md. A set gathers the
 * FMU's inputs from the signal vector by index into its buffer, then calls fmi2SetReal; a get
 * calls fmi2GetReal straight into the FMU's slice of the signal vector. Values are copied,
 * never converted, so the results are the Python loop's bit for bit.
 *
 * C99, no library but the C runtime's headers; built by build/native.py. */
#include <stddef.h>

#define EXPORT __attribute__((visibility("default")))

typedef int (*SetRealFn)(void *c, const unsigned int vr[], size_t n, const double value[]);
typedef int (*GetRealFn)(void *c, const unsigned int vr[], size_t n, double value[]);
typedef int (*DoStepFn)(void *c, double t, double h, int no_set_state_prior);

enum { OP_SET = 0, OP_GET = 1, OP_STEP = 2 };

/* One call of the plan (the layout of TakeoverOp in stepper.py) */
typedef struct {
    long long kind;             /* OP_SET, OP_GET or OP_STEP */
    void *fn;                   /* the FMU's fmi2SetReal, fmi2GetReal or fmi2DoStep */
    void *component;            /* its fmi2Component */
    const unsigned int *vr;     /* set, get: the value references */
    size_t n;                   /* set, get: how many */
    const long long *src;       /* set: the index in the signal vector of each input */
    double *values;             /* set: the staging buffer; get: the FMU's slice of signals */
} TakeoverOp;

/* The ABI version of the plan's layout: the loader refuses a library of another one. */
EXPORT int takeover_stepper_abi(void) { return (int)(1000 + sizeof(TakeoverOp)); }

/* Run ops[0 .. n) in order (a step at time t over h). Returns the index of the first call
 * whose status is above fmi2Warning, with that status in *status, or n when all succeeded
 * (then *status is 0). An unknown kind stops the plan with status -1. */
EXPORT long long takeover_run_plan(const TakeoverOp *ops, long long n, const double *signals,
                                   double t, double h, int *status)
{
    long long i;
    size_t j;
    int s = 0;
    for (i = 0; i < n; i++) {
        const TakeoverOp *op = &ops[i];
        switch (op->kind) {
        case OP_SET:
            for (j = 0; j < op->n; j++) op->values[j] = signals[op->src[j]];
            s = ((SetRealFn)op->fn)(op->component, op->vr, op->n, op->values);
            break;
        case OP_GET:
            s = ((GetRealFn)op->fn)(op->component, op->vr, op->n, op->values);
            break;
        case OP_STEP:
            s = ((DoStepFn)op->fn)(op->component, t, h, 1);
            break;
        default:
            s = -1;
        }
        if (s > 1 || s < 0) {
            *status = s;
            return i;
        }
    }
    *status = 0;
    return n;
}
