/* host.c - a minimal native (non-Python) FMI 2.0 co-simulation host for the tests.
 *
 *   host FMU_DIR [--set VR=VALUE]... [--set-int VR=VALUE]... [--out VR[,VR...]]...
 *                [--input FILE] [--step H] [--stop T] [--rollback K] [--bench N] [--spec FILE]
 *
 * FMU_DIR is an extracted FMU. The host reads modelIdentifier and guid from its
 * modelDescription.xml, dlopens binaries/linux64/<modelIdentifier>.so, instantiates it with a
 * logger that prints to stderr, sets the Real values of --set in initialization mode, steps
 * from 0 to --stop at --step, and prints the Real values of --out as CSV on stdout (one row
 * after initialization, one after every step). --spec FILE reads more of the same options
 * from a file (whitespace-separated, '#' starts a comment). --set-int sets an Integer in
 * initialization mode. --input FILE is a CSV whose header is "time,VR,VR,..." and whose row k
 * holds the Real inputs at tick k (one row per printed row): at every tick the host sets
 * row k's inputs, reads the outputs (so outputs with direct feedthrough see them), then
 * steps from t_k. --rollback K takes the FMU state at tick K (fmi2GetFMUstate, then
 * fmi2SerializeFMUstate into a buffer and fmi2FreeFMUstate), runs on to --stop, then
 * restores it (fmi2DeSerializeFMUstate, fmi2SetFMUstate) and runs ticks K.. again, printing
 * a line "rollback" and the rows again. --states FILE, after initialization, deserialises each
 * record of FILE (a 4-byte little-endian length, then that many bytes) and prints "state K ok"
 * (fmi2DeSerializeFMUstate and fmi2SetFMUstate of it returned fmi2OK, and the state was freed) or
 * "state K error" (fmi2DeSerializeFMUstate returned fmi2Error and handed out no state) before the
 * rows; anything else (a state handed out with fmi2Error, a state that deserialises but does
 * not set, fmi2Fatal) exits with status 3. --bench N times N fmi2GetReal
 * calls of the outputs and N fmi2DoStep calls afterwards and prints microseconds per call to
 * stderr. Exit status: 0 ok, 1 usage or loading, 2 fmi2Instantiate returned NULL, 3 a call
 * failed.
 */
#define _XOPEN_SOURCE 700
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2_types.h"

#define MAX_VARS 256

static unsigned set_vr[MAX_VARS], out_vr[MAX_VARS], int_vr[MAX_VARS], in_vr[MAX_VARS];
static double set_value[MAX_VARS];
static int int_value[MAX_VARS];
static size_t n_set = 0, n_out = 0, n_int = 0, n_in = 0;
static double step = 0.01, stop = 1.0;
static long bench = 0, rollback = -1;
static const char *states_file = NULL;
static double *in_rows = NULL; /* n_rows x n_in */
static long n_rows = 0;

static const char *STATUS[] = {"ok", "warning", "discard", "error", "fatal", "pending"};

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char buf[8192];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    fprintf(stderr, "[%s] %s (%s): %s\n", (unsigned)status < 6 ? STATUS[status] : "?",
            name ? name : "", category ? category : "", buf);
}

static char *read_file(const char *path)
{
    FILE *fp = fopen(path, "rb");
    long n;
    char *text;
    if (fp == NULL) return NULL;
    fseek(fp, 0, SEEK_END);
    n = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    text = malloc((size_t)n + 1);
    if (text != NULL && fread(text, 1, (size_t)n, fp) != (size_t)n) { free(text); text = NULL; }
    if (text != NULL) text[n] = '\0';
    fclose(fp);
    return text;
}

/* the value of attribute `attr` (e.g. ' guid="') after `after` in xml, copied into out */
static int xml_attribute(const char *xml, const char *after, const char *attr, char *out, size_t size)
{
    const char *p = after ? strstr(xml, after) : xml;
    const char *end;
    if (p == NULL || (p = strstr(p, attr)) == NULL) return 0;
    p += strlen(attr);
    if ((end = strchr(p, '"')) == NULL || (size_t)(end - p) >= size) return 0;
    memcpy(out, p, (size_t)(end - p));
    out[end - p] = '\0';
    return 1;
}

static int option(const char *key, const char *value);
static char *read_file(const char *path);

static int read_inputs(const char *path)
{
    char *text = read_file(path), *line, *save = NULL, *tok, *tsave = NULL;
    long cap = 0;
    if (text == NULL) { fprintf(stderr, "host: cannot read input file %s\n", path); return 0; }
    for (line = strtok_r(text, "\n", &save); line; line = strtok_r(NULL, "\n", &save)) {
        size_t col = 0;
        if (n_in == 0 && n_rows == 0 && strncmp(line, "time", 4) == 0) { /* the header: VRs */
            for (tok = strtok_r(line, ",\r", &tsave), tok = strtok_r(NULL, ",\r", &tsave);
                 tok && n_in < MAX_VARS; tok = strtok_r(NULL, ",\r", &tsave))
                in_vr[n_in++] = (unsigned)strtoul(tok, NULL, 10);
            continue;
        }
        if (n_rows >= cap) {
            cap = cap ? 2 * cap : 256;
            in_rows = realloc(in_rows, (size_t)cap * (n_in ? n_in : 1) * sizeof(double));
        }
        tok = strtok_r(line, ",\r", &tsave); /* time */
        for (tok = strtok_r(NULL, ",\r", &tsave); tok && col < n_in; tok = strtok_r(NULL, ",\r", &tsave))
            in_rows[n_rows * (long)n_in + (long)col++] = strtod(tok, NULL);
        if (col != n_in) { fprintf(stderr, "host: row %ld of %s has %zu inputs, not %zu\n", n_rows, path, col, n_in); free(text); return 0; }
        n_rows++;
    }
    free(text);
    return 1;
}

static int read_spec(const char *path)
{
    char *text = read_file(path), *tok, *save = NULL, *line, *lsave = NULL;
    if (text == NULL) { fprintf(stderr, "host: cannot read spec file %s\n", path); return 0; }
    for (line = strtok_r(text, "\n", &lsave); line; line = strtok_r(NULL, "\n", &lsave)) {
        char *hash = strchr(line, '#');
        char *key = NULL;
        if (hash) *hash = '\0';
        for (tok = strtok_r(line, " \t\r", &save); tok; tok = strtok_r(NULL, " \t\r", &save)) {
            if (key == NULL) { key = tok; continue; }
            if (!option(key, tok)) { free(text); return 0; }
            key = NULL;
        }
        if (key != NULL) { fprintf(stderr, "host: %s needs a value\n", key); free(text); return 0; }
    }
    free(text);
    return 1;
}

static int option(const char *key, const char *value)
{
    if (strcmp(key, "--set") == 0) {
        char *eq = strchr(value, '=');
        if (eq == NULL || n_set >= MAX_VARS) { fprintf(stderr, "host: bad --set %s\n", value); return 0; }
        set_vr[n_set] = (unsigned)strtoul(value, NULL, 10);
        set_value[n_set++] = strtod(eq + 1, NULL);
    } else if (strcmp(key, "--set-int") == 0) {
        char *eq = strchr(value, '=');
        if (eq == NULL || n_int >= MAX_VARS) { fprintf(stderr, "host: bad --set-int %s\n", value); return 0; }
        int_vr[n_int] = (unsigned)strtoul(value, NULL, 10);
        int_value[n_int++] = (int)strtol(eq + 1, NULL, 10);
    } else if (strcmp(key, "--input") == 0) {
        return read_inputs(value);
    } else if (strcmp(key, "--states") == 0) {
        states_file = value;
    } else if (strcmp(key, "--rollback") == 0) {
        rollback = strtol(value, NULL, 10);
    } else if (strcmp(key, "--out") == 0) {
        char *copy = strdup(value), *tok, *save = NULL;
        for (tok = strtok_r(copy, ",", &save); tok && n_out < MAX_VARS; tok = strtok_r(NULL, ",", &save))
            out_vr[n_out++] = (unsigned)strtoul(tok, NULL, 10);
        free(copy);
    } else if (strcmp(key, "--step") == 0) {
        step = strtod(value, NULL);
    } else if (strcmp(key, "--stop") == 0) {
        stop = strtod(value, NULL);
    } else if (strcmp(key, "--bench") == 0) {
        bench = strtol(value, NULL, 10);
    } else if (strcmp(key, "--spec") == 0) {
        return read_spec(value);
    } else {
        fprintf(stderr, "host: unknown option %s\n", key);
        return 0;
    }
    return 1;
}

#define LOAD(name) (*(void **)(&name) = dlsym(lib, "fmi2" #name))
#define CHECK(call)                                                                       \
    do {                                                                                  \
        fmi2Status s_ = (call);                                                           \
        if (s_ > fmi2Warning) {                                                           \
            fprintf(stderr, "host: %s returned %s\n", #call, STATUS[s_ < 6 ? s_ : 5]);    \
            return 3;                                                                     \
        }                                                                                 \
    } while (0)

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv)
{
    char path[4096], model_id[256], guid[256], uri[4200];
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2DoStepTYPE *DoStep;
    fmi2TerminateTYPE *Terminate;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2FMUstate fmu_state = NULL;
    fmi2Byte *saved = NULL;
    size_t saved_size = 0;
    int pass;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    double values[MAX_VARS], t = 0.0;
    fmi2Component c;
    char *xml, *dir;
    void *lib;
    long k, n_steps;
    int i;
    size_t j;

    if (argc < 2) { fprintf(stderr, "usage: host FMU_DIR [options] (see host.c)\n"); return 1; }
    dir = realpath(argv[1], NULL);
    if (dir == NULL) { fprintf(stderr, "host: no such directory %s\n", argv[1]); return 1; }
    for (i = 2; i + 1 < argc; i += 2)
        if (!option(argv[i], argv[i + 1])) return 1;
    if (i < argc) { fprintf(stderr, "host: %s needs a value\n", argv[i]); return 1; }

    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    if ((xml = read_file(path)) == NULL) { fprintf(stderr, "host: cannot read %s\n", path); return 1; }
    if (!xml_attribute(xml, "<CoSimulation", "modelIdentifier=\"", model_id, sizeof model_id) ||
        !xml_attribute(xml, "<fmiModelDescription", " guid=\"", guid, sizeof guid)) {
        fprintf(stderr, "host: no modelIdentifier or guid in %s\n", path);
        return 1;
    }
    free(xml);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model_id);
    if ((lib = dlopen(path, RTLD_NOW | RTLD_LOCAL)) == NULL) {
        fprintf(stderr, "host: dlopen %s: %s\n", path, dlerror());
        return 1;
    }
    if (!LOAD(Instantiate) || !LOAD(FreeInstance) || !LOAD(SetupExperiment) ||
        !LOAD(EnterInitializationMode) || !LOAD(ExitInitializationMode) || !LOAD(SetReal) ||
        !LOAD(GetReal) || !LOAD(DoStep) || !LOAD(Terminate) || !LOAD(SetInteger) ||
        !LOAD(GetFMUstate) || !LOAD(SetFMUstate) || !LOAD(FreeFMUstate) ||
        !LOAD(SerializedFMUstateSize) || !LOAD(SerializeFMUstate) || !LOAD(DeSerializeFMUstate)) {
        fprintf(stderr, "host: %s lacks an FMI 2.0 function\n", path);
        return 1;
    }
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    c = Instantiate("native_host", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (c == NULL) { fprintf(stderr, "host: fmi2Instantiate returned NULL\n"); return 2; }
    CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, stop));
    CHECK(EnterInitializationMode(c));
    for (j = 0; j < n_set; j++) CHECK(SetReal(c, &set_vr[j], 1, &set_value[j]));
    for (j = 0; j < n_int; j++) CHECK(SetInteger(c, &int_vr[j], 1, &int_value[j]));
    CHECK(ExitInitializationMode(c));

    if (states_file != NULL) { /* bytes from anywhere: each refused or set, the instance goes on */
        FILE *fp = fopen(states_file, "rb");
        unsigned char len[4];
        long record = 0;
        if (fp == NULL) { fprintf(stderr, "host: cannot read %s\n", states_file); return 1; }
        while (fread(len, 1, 4, fp) == 4) {
            size_t n = (size_t)len[0] | (size_t)len[1] << 8 | (size_t)len[2] << 16 | (size_t)len[3] << 24;
            fmi2Byte *buf = malloc(n ? n : 1);
            fmi2Status st;
            if (buf == NULL || fread(buf, 1, n, fp) != n) {
                fprintf(stderr, "host: record %ld of %s is truncated\n", record, states_file);
                return 1;
            }
            fmu_state = NULL;
            st = DeSerializeFMUstate(c, buf, n, &fmu_state);
            free(buf);
            if (st == fmi2OK) {
                CHECK(SetFMUstate(c, fmu_state));
                CHECK(FreeFMUstate(c, &fmu_state));
                printf("state %ld ok\n", record);
            } else if (st == fmi2Error && fmu_state == NULL) {
                printf("state %ld error\n", record);
            } else {
                fprintf(stderr, "host: state %ld: fmi2DeSerializeFMUstate returned %s%s\n", record,
                        STATUS[st < 6 ? st : 5], fmu_state ? " and handed out a state" : "");
                return 3;
            }
            record++;
        }
        fclose(fp);
    }
    printf("time");
    for (j = 0; j < n_out; j++) printf(",%u", out_vr[j]);
    printf("\n");
    n_steps = (long)(stop / step + 0.5);
    if (n_in && n_rows < n_steps + 1) {
        fprintf(stderr, "host: the input file has %ld rows, %ld needed\n", n_rows, n_steps + 1);
        return 1;
    }
    for (pass = 0; pass < (rollback >= 0 ? 2 : 1); pass++) {
        long k0 = pass ? rollback : 0;
        if (pass) { /* back to tick `rollback`, from the serialised state */
            printf("rollback\n");
            CHECK(DeSerializeFMUstate(c, saved, saved_size, &fmu_state));
            CHECK(SetFMUstate(c, fmu_state));
            CHECK(FreeFMUstate(c, &fmu_state));
        }
        for (k = k0; k <= n_steps; k++) {
            t = k * step; /* integer ticks: no drift */
            if (!pass && k == rollback) {
                CHECK(GetFMUstate(c, &fmu_state));
                CHECK(SerializedFMUstateSize(c, fmu_state, &saved_size));
                saved = malloc(saved_size ? saved_size : 1);
                CHECK(SerializeFMUstate(c, fmu_state, saved, saved_size));
                CHECK(FreeFMUstate(c, &fmu_state));
            }
            if (n_in) CHECK(SetReal(c, in_vr, n_in, &in_rows[k * (long)n_in]));
            if (n_out) CHECK(GetReal(c, out_vr, n_out, values));
            printf("%.17g", t);
            for (j = 0; j < n_out; j++) printf(",%.17g", values[j]);
            printf("\n");
            if (k < n_steps) CHECK(DoStep(c, t, step, fmi2True));
        }
    }
    t = n_steps * step;
    if (bench > 0) {
        double t0 = now();
        for (k = 0; k < bench; k++) CHECK(GetReal(c, out_vr, n_out ? n_out : 1, values));
        fprintf(stderr, "bench fmi2GetReal(%zu values): %.3f us/call\n", n_out, 1e6 * (now() - t0) / bench);
        t0 = now();
        for (k = 0; k < bench; k++) CHECK(DoStep(c, t + k * step, step, fmi2True));
        fprintf(stderr, "bench fmi2DoStep: %.3f us/call\n", 1e6 * (now() - t0) / bench);
    }
    CHECK(Terminate(c));
    FreeInstance(c);
    free(saved);
    free(in_rows);
    free(dir);
    return 0;
}
