/* fmi2_front.c - the native front library of the project's FMUs (FMI 2.0 co-simulation).
 *
 * Every FMU ships this library as binaries/linux64/<Model>.so and pythonfmu's export library
 * as binaries/linux64/<Model>_pythonfmu.so. The front
 *
 *  1. makes a Python interpreter available when the host is not Python: if Py_IsInitialized
 *     is already resolvable in the process (fmpy, libcosimpy, any Python host) nothing is
 *     done; otherwise libpython3.11 is loaded with RTLD_GLOBAL and initialized here, with
 *     the home and site-packages the build wrote into resources/python.txt (or those of the
 *     TAKEOVER_FMU_* environment variables), and the packages the FMUs import are checked;
 *  2. loads the pythonfmu library next to itself (RTLD_LOCAL) and forwards every function
 *     of the FMI 2.0 co-simulation API to it;
 *  3. wraps the host's logger: a call during which an error was logged returns fmi2Error
 *     even if pythonfmu returned fmi2OK or fmi2Discard (the facades report a refused value
 *     by logging an error: FMI asks for fmi2Error then);
 *  4. guards the host: after fmi2Fatal an instance only accepts fmi2FreeInstance, NULL
 *     components and NULL arrays are refused, and the obvious call-sequence errors of the
 *     FMI 2.0 co-simulation state machine return fmi2Error with a message.
 *
 * Nothing of Python's C API is linked: every Python function is looked up with dlsym, so
 * the library loads in any process. See docs/native_hosts.md.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2_types.h"

#define EXPORT __attribute__((visibility("default")))
#define FRONT_MAGIC 0x46524f4eu /* "FRON" */
#define MAX_SITE_DIRS 8
#define MAX_PATH 4096
#define MAX_MSG 2048

/* ------------------------------------------------------------------ the inner library */

typedef struct {
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} Inner;

/* the names, in the order of the members of Inner */
static const char *const INNER_NAMES[] = {
    "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance", "fmi2SetupExperiment",
    "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset",
    "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString",
    "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString",
    "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
    "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
};
#define N_INNER (sizeof INNER_NAMES / sizeof INNER_NAMES[0])

typedef union {
    Inner fn;
    void *ptr[N_INNER];
} InnerTable;

/* ------------------------------------------------------------ the per-instance struct */

typedef enum { S_INSTANTIATED, S_INIT_MODE, S_STEP_COMPLETE, S_TERMINATED } State;

static const char *const STATE_NAMES[] = {"instantiated", "initialization mode", "step complete",
                                          "terminated"};

typedef struct {
    unsigned magic;
    fmi2CallbackFunctions host;  /* the host's callbacks, as given */
    fmi2CallbackFunctions inner; /* the copy pythonfmu gets: our logger, env = this struct */
    fmi2Component component;     /* pythonfmu's component */
    char *name;
    fmi2Status worst;     /* the worst status logged during the current call */
    int dead;             /* an inner call returned fmi2Fatal */
    const char *dead_in;  /* ... this one */
    int logging_on;
    State state;
} Front;

/* ------------------------------------------------------------------- global state */

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static void *g_inner_handle = NULL;
static InnerTable g_inner;
static int g_python_ready = 0;         /* the interpreter is initialized and usable */
static char g_python_error[MAX_MSG];   /* a failure that cannot be undone in this process */
static char g_python_info[MAX_MSG];    /* how Python was found (logged when loggingOn) */

/* ------------------------------------------------------------------------ logging */

static const char *status_category(fmi2Status s)
{
    switch (s) {
    case fmi2OK: return "logStatusOK";
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logStatusPending";
    }
}

/* the front's own messages: to the host's logger, or to stderr when there is none */
static void host_log(const fmi2CallbackFunctions *cb, void *env, const char *name, fmi2Status s,
                     const char *fmt, ...) __attribute__((format(printf, 5, 6)));

/* Pass a formatted message to a host logger. The message itself is the format argument,
 * with every '%' doubled: a host that formats (vsnprintf) prints it unchanged, and so does,
 * but for a doubled '%', a host that reads the argument as plain text (a ctypes callback
 * without a varargs proxy; forwarding with "%s" would show such hosts just "%s"). */
static void forward(fmi2CallbackLogger logger, void *env, const char *name, fmi2Status s,
                    const char *category, const char *msg)
{
    char stack[MAX_MSG * 2];
    char *out = stack;
    size_t n = 0, percents = 0;
    const char *p;
    for (p = msg; *p; p++) percents += (*p == '%');
    if (percents == 0) {
        logger(env, name, s, category, msg);
        return;
    }
    if (strlen(msg) + percents + 1 > sizeof stack &&
        (out = malloc(strlen(msg) + percents + 1)) == NULL) {
        logger(env, name, s, category, "%s", msg);
        return;
    }
    for (p = msg; *p; p++) {
        out[n++] = *p;
        if (*p == '%') out[n++] = '%';
    }
    out[n] = '\0';
    logger(env, name, s, category, out);
    if (out != stack) free(out);
}

static void host_log(const fmi2CallbackFunctions *cb, void *env, const char *name, fmi2Status s,
                     const char *fmt, ...)
{
    char msg[MAX_MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (cb != NULL && cb->logger != NULL)
        forward(cb->logger, env, name ? name : "", s, status_category(s), msg);
    else
        fprintf(stderr, "[%s] %s: %s\n", status_category(s), name ? name : "FMU", msg);
}

#define FRONT_LOG(f, s, ...) host_log(&(f)->host, (f)->host.componentEnvironment, (f)->name, s, __VA_ARGS__)

/* the logger pythonfmu calls: remember the worst status, format, forward with "%s" */
static void front_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                         fmi2String category, fmi2String message, ...)
{
    Front *f = (Front *)env;
    char stack[MAX_MSG];
    char *msg = stack;
    va_list ap, ap2;
    int n;

    if (f == NULL || f->magic != FRONT_MAGIC) return;
    if (status > f->worst && status != fmi2Pending) f->worst = status;
    if (f->host.logger == NULL) return;
    if (message == NULL) message = "";
    va_start(ap, message);
    va_copy(ap2, ap);
    n = vsnprintf(stack, sizeof stack, message, ap);
    if (n >= (int)sizeof stack) {
        char *heap = malloc((size_t)n + 1);
        if (heap != NULL) {
            vsnprintf(heap, (size_t)n + 1, message, ap2);
            msg = heap;
        }
    } else if (n < 0) {
        msg = (char *)message;
    }
    va_end(ap2);
    va_end(ap);
    forward(f->host.logger, f->host.componentEnvironment, name ? name : f->name, status,
            category ? category : status_category(status), msg);
    if (msg != stack && msg != message) free(msg);
}

/* ------------------------------------------------------------------ own location */

/* the directory holding this library (binaries/linux64 of the extracted FMU) */
static const char own_anchor = 0;

static int own_directory(char *dir, size_t size, char *file, size_t file_size)
{
    Dl_info info;
    char real[PATH_MAX];
    char *slash;
    if (dladdr(&own_anchor, &info) == 0 || info.dli_fname == NULL) return 0;
    if (realpath(info.dli_fname, real) == NULL) {
        if (strlen(info.dli_fname) >= sizeof real) return 0;
        strcpy(real, info.dli_fname);
    }
    slash = strrchr(real, '/');
    if (slash == NULL) return 0;
    if (file != NULL) snprintf(file, file_size, "%s", slash + 1);
    *slash = '\0';
    snprintf(dir, size, "%s", real);
    return 1;
}

static int is_file(const char *path)
{
    struct stat st;
    return path != NULL && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* --------------------------------------------------------------- resources/python.txt */

typedef struct {
    char libpython[MAX_PATH];
    char home[MAX_PATH];
    char version[32];
    char modules[512];
    char site[MAX_SITE_DIRS][MAX_PATH];
    int n_site;
    char source[MAX_PATH]; /* where the settings were read */
} PythonSettings;

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t'))
        s[--n] = '\0';
}

static void read_python_txt(const char *dir, PythonSettings *ps)
{
    char line[MAX_PATH + 64];
    FILE *fp;
    snprintf(ps->source, sizeof ps->source, "%s/../../resources/python.txt", dir);
    fp = fopen(ps->source, "r");
    if (fp == NULL) return;
    while (fgets(line, sizeof line, fp) != NULL) {
        char *eq;
        trim(line);
        if (line[0] == '#' || (eq = strchr(line, '=')) == NULL) continue;
        *eq = '\0';
        if (strcmp(line, "libpython") == 0)
            snprintf(ps->libpython, sizeof ps->libpython, "%s", eq + 1);
        else if (strcmp(line, "home") == 0)
            snprintf(ps->home, sizeof ps->home, "%s", eq + 1);
        else if (strcmp(line, "version") == 0)
            snprintf(ps->version, sizeof ps->version, "%s", eq + 1);
        else if (strcmp(line, "modules") == 0)
            snprintf(ps->modules, sizeof ps->modules, "%s", eq + 1);
        else if (strcmp(line, "site") == 0 && ps->n_site < MAX_SITE_DIRS)
            snprintf(ps->site[ps->n_site++], MAX_PATH, "%s", eq + 1);
    }
    fclose(fp);
}

static void apply_environment(PythonSettings *ps)
{
    const char *v;
    if ((v = getenv("TAKEOVER_FMU_LIBPYTHON")) != NULL && *v)
        snprintf(ps->libpython, sizeof ps->libpython, "%s", v);
    if ((v = getenv("TAKEOVER_FMU_PYTHONHOME")) != NULL && *v)
        snprintf(ps->home, sizeof ps->home, "%s", v);
    if ((v = getenv("TAKEOVER_FMU_SITE_PACKAGES")) != NULL && *v) {
        const char *p = v;
        ps->n_site = 0;
        while (*p && ps->n_site < MAX_SITE_DIRS) {
            const char *colon = strchr(p, ':');
            size_t n = colon ? (size_t)(colon - p) : strlen(p);
            if (n > 0 && n < MAX_PATH) {
                memcpy(ps->site[ps->n_site], p, n);
                ps->site[ps->n_site++][n] = '\0';
            }
            p += n + (colon ? 1 : 0);
        }
    }
}

/* Ask a Python interpreter where its libpython, home and site-packages are: the fallback
 * when the Python the FMU was built with is not on this machine. The interpreter is
 * TAKEOVER_FMU_PYTHON, else python3.11 (the FMU's version) on PATH. Returns 1 when it
 * answered with a shared libpython that exists. */
static int discover_python(PythonSettings *ps)
{
    char cmd[MAX_PATH + 512], line[MAX_PATH + 64], exe[MAX_PATH];
    const char *v = getenv("TAKEOVER_FMU_PYTHON");
    PythonSettings found;
    size_t i, n = 0;
    FILE *fp;
    if (v != NULL && *v) {
        exe[n++] = '\'';  /* single-quoted for /bin/sh */
        for (i = 0; v[i] && n + 5 < sizeof exe; i++) {
            if (v[i] == '\'') { memcpy(exe + n, "'\\''", 4); n += 4; }
            else exe[n++] = v[i];
        }
        exe[n++] = '\'';
        exe[n] = '\0';
    } else {
        snprintf(exe, sizeof exe, "python%s", ps->version[0] ? ps->version : "3.11");
    }
    snprintf(cmd, sizeof cmd,
             "%s -c \"import site, sys, sysconfig as c; v = c.get_config_var; "
             "print('libpython=' + str(v('LIBDIR')) + '/' + str(v('LDLIBRARY'))); "
             "print('home=' + sys.base_prefix); "
             "[print('site=' + p) for p in site.getsitepackages()]\" 2>/dev/null", exe);
    fp = popen(cmd, "r");
    if (fp == NULL) return 0;
    memset(&found, 0, sizeof found);
    while (fgets(line, sizeof line, fp) != NULL) {
        char *eq;
        trim(line);
        if ((eq = strchr(line, '=')) == NULL) continue;
        *eq = '\0';
        if (strcmp(line, "libpython") == 0)
            snprintf(found.libpython, sizeof found.libpython, "%s", eq + 1);
        else if (strcmp(line, "home") == 0)
            snprintf(found.home, sizeof found.home, "%s", eq + 1);
        else if (strcmp(line, "site") == 0 && found.n_site < MAX_SITE_DIRS)
            snprintf(found.site[found.n_site++], MAX_PATH, "%s", eq + 1);
    }
    if (pclose(fp) != 0 || !is_file(found.libpython)) return 0;
    snprintf(ps->libpython, sizeof ps->libpython, "%s", found.libpython);
    snprintf(ps->home, sizeof ps->home, "%s", found.home);
    memcpy(ps->site, found.site, sizeof ps->site);
    ps->n_site = found.n_site;
    snprintf(ps->source, sizeof ps->source, "the interpreter %s (%s)", v && *v ? v : exe,
             v && *v ? "TAKEOVER_FMU_PYTHON" : "on PATH");
    return 1;
}

/* ---------------------------------------------------------------- Python, when needed */

typedef int PyIsInitializedFn(void);
typedef const char *PyGetVersionFn(void);
typedef void PySetPythonHomeFn(const wchar_t *);
typedef wchar_t *PyDecodeLocaleFn(const char *, size_t *);
typedef void PyInitializeExFn(int);
typedef int PyRunSimpleStringFlagsFn(const char *, void *);
typedef void *PySysGetObjectFn(const char *);
typedef const char *PyUnicodeAsUTF8Fn(void *);
typedef void *PyEvalSaveThreadFn(void);

/* dlsym into a function pointer without the object/function pointer cast warning */
#define LOOKUP(handle, var, name) (*(void **)(&(var)) = dlsym((handle), (name)))

/* Append s as a Python single-quoted string literal. */
static void py_literal(char *out, size_t size, const char *s)
{
    size_t n = strlen(out);
    if (n + 1 < size) out[n++] = '\'';
    for (; *s && n + 3 < size; s++) {
        if (*s == '\\' || *s == '\'') out[n++] = '\\';
        if (*s == '\n') { out[n++] = '\\'; out[n++] = 'n'; continue; }
        out[n++] = *s;
    }
    if (n + 1 < size) out[n++] = '\'';
    out[n] = '\0';
}

/* Initialize the interpreter of `lib` (a dlopen handle or RTLD_DEFAULT) with ps; the GIL
 * is released on success. Returns 1 or 0 with err filled in. */
static int initialize_python(void *lib, const PythonSettings *ps, const char *libpath, char *err,
                             size_t esize)
{
    PyGetVersionFn *get_version;
    PySetPythonHomeFn *set_home;
    PyDecodeLocaleFn *decode;
    PyInitializeExFn *init;
    PyRunSimpleStringFlagsFn *run;
    PySysGetObjectFn *sys_get;
    PyUnicodeAsUTF8Fn *as_utf8;
    PyEvalSaveThreadFn *save_thread;
    int *no_site;
    static wchar_t *home_w = NULL; /* Py_SetPythonHome keeps the pointer */
    char minor[16], stdlib[MAX_PATH + 64], code[16384];
    const char *version;
    const char *missing = NULL;
    void *obj;
    int i, ok;

    LOOKUP(lib, get_version, "Py_GetVersion");
    LOOKUP(lib, set_home, "Py_SetPythonHome");
    LOOKUP(lib, decode, "Py_DecodeLocale");
    LOOKUP(lib, init, "Py_InitializeEx");
    LOOKUP(lib, run, "PyRun_SimpleStringFlags");
    LOOKUP(lib, sys_get, "PySys_GetObject");
    LOOKUP(lib, as_utf8, "PyUnicode_AsUTF8");
    LOOKUP(lib, save_thread, "PyEval_SaveThread");
    if (!get_version || !set_home || !decode || !init || !run || !sys_get || !as_utf8 || !save_thread) {
        snprintf(err, esize, "%s does not export the Python 3 C API this FMU needs (Py_InitializeEx, "
                 "Py_SetPythonHome, ...); set TAKEOVER_FMU_LIBPYTHON to the libpython3.11.so of a "
                 "Python 3.11 installation", libpath);
        return 0;
    }
    version = get_version();
    /* "3.11.7 (main, ...)" -> "3.11" */
    for (i = 0; version[i] && version[i] != ' ' && i < (int)sizeof minor - 1; i++) minor[i] = version[i];
    minor[i] = '\0';
    if (strchr(minor, '.') && strchr(strchr(minor, '.') + 1, '.')) *strchr(strchr(minor, '.') + 1, '.') = '\0';
    if (ps->version[0] && strcmp(minor, ps->version) != 0) {
        snprintf(err, esize, "%s is Python %s, but this FMU was built for Python %s (its packages "
                 "and pythonfmu need that version); set TAKEOVER_FMU_LIBPYTHON to the "
                 "libpython%s.so of a Python %s", libpath, minor, ps->version, ps->version, ps->version);
        return 0;
    }
    if (ps->home[0]) {
        /* Without its standard library Py_InitializeEx aborts the process: check first. */
        snprintf(stdlib, sizeof stdlib, "%s/lib/python%s/os.py", ps->home, minor);
        if (!is_file(stdlib)) {
            snprintf(err, esize, "the Python standard library was not found: %s does not exist "
                     "(the home of Python is %s, from %s); set TAKEOVER_FMU_PYTHONHOME to the "
                     "prefix of the Python %s installation whose libpython is used "
                     "(python%s -c 'import sys; print(sys.base_prefix)')", stdlib, ps->home,
                     getenv("TAKEOVER_FMU_PYTHONHOME") ? "TAKEOVER_FMU_PYTHONHOME" : ps->source,
                     minor, minor);
            return 0;
        }
        if (home_w == NULL) home_w = decode(ps->home, NULL);
        if (home_w == NULL) {
            snprintf(err, esize, "cannot decode the Python home %s", ps->home);
            return 0;
        }
        set_home(home_w);
    }
    /* No automatic site: the base installation's site-packages (and the user's) must not come
     * before the environment's, as in a venv without system site-packages; the site dirs of
     * python.txt are added below, .pth files included. */
    LOOKUP(lib, no_site, "Py_NoSiteFlag");
    if (no_site != NULL && ps->n_site > 0) *no_site = 1;
    init(0); /* 0: leave the host's signal handlers alone */

    /* the site-packages (with their .pth files), then the packages the FMUs import */
    snprintf(code, sizeof code, "import sys, site\nfor _d in [");
    for (i = 0; i < ps->n_site; i++) {
        py_literal(code, sizeof code, ps->site[i]);
        strncat(code, ",", sizeof code - strlen(code) - 1);
    }
    strncat(code, "]:\n    site.addsitedir(_d)\n_missing = []\nfor _m in ", sizeof code - strlen(code) - 1);
    py_literal(code, sizeof code, ps->modules);
    strncat(code, ".split():\n    try:\n        __import__(_m)\n    except Exception as _e:\n"
            "        _missing.append('%s (%s: %s)' % (_m, type(_e).__name__, _e))\n"
            "sys._takeover_fmu_missing = '; '.join(_missing)\n"
            "del _d, _m, _missing\n", sizeof code - strlen(code) - 1);
    ok = run(code, NULL) == 0;
    obj = sys_get("_takeover_fmu_missing");
    if (obj != NULL) missing = as_utf8(obj);
    if (!ok) {
        snprintf(err, esize, "the Python start-up code of the FMU failed (see stderr)");
    } else if (missing != NULL && missing[0]) {
        char sites[2048] = "";
        for (i = 0; i < ps->n_site; i++) {
            if (i) strncat(sites, ":", sizeof sites - strlen(sites) - 1);
            strncat(sites, ps->site[i], sizeof sites - strlen(sites) - 1);
        }
        snprintf(err, esize, "Python packages the FMU needs cannot be imported: %s. The "
                 "site-packages searched were '%s' (from %s); set TAKEOVER_FMU_PYTHON to the python%s "
                 "of an environment that has %s installed (pip install numpy scipy attrs), or "
                 "TAKEOVER_FMU_SITE_PACKAGES to its site-packages folder(s) (':'-separated)",
                 missing, sites,
                 getenv("TAKEOVER_FMU_SITE_PACKAGES") ? "TAKEOVER_FMU_SITE_PACKAGES" : ps->source,
                 minor, ps->modules);
        ok = 0;
    }
    save_thread(); /* pythonfmu takes the GIL with PyGILState_Ensure on every call */
    if (ok)
        snprintf(g_python_info, sizeof g_python_info, "Python %s from %s initialized by the FMU "
                 "(home %s, %d site dir(s), settings from %s)", minor, libpath,
                 ps->home[0] ? ps->home : "(built in)", ps->n_site, ps->source);
    return ok;
}

/* Make sure an initialized interpreter is in the process; called with g_lock held. */
static int ensure_python(const char *dir, char *err, size_t esize)
{
    PyIsInitializedFn *is_init = NULL;
    PythonSettings ps;
    void *lib;

    if (g_python_ready) return 1;
    if (g_python_error[0]) { /* e.g. an interpreter without the packages: stays so */
        snprintf(err, esize, "%s", g_python_error);
        return 0;
    }
    LOOKUP(RTLD_DEFAULT, is_init, "Py_IsInitialized");
    if (is_init != NULL && is_init()) { /* a Python host, or an earlier instance */
        if (!g_python_info[0])
            snprintf(g_python_info, sizeof g_python_info, "Python: the host's interpreter");
        g_python_ready = 1;
        return 1;
    }
    memset(&ps, 0, sizeof ps);
    read_python_txt(dir, &ps);
    if (getenv("TAKEOVER_FMU_PYTHON") != NULL && *getenv("TAKEOVER_FMU_PYTHON"))
        discover_python(&ps);  /* the user names an interpreter: it wins over python.txt */
    else if (!getenv("TAKEOVER_FMU_LIBPYTHON") && !is_file(ps.libpython))
        discover_python(&ps);  /* the build's Python is not on this machine: python3.11 on PATH */
    apply_environment(&ps);
    if (is_init != NULL) { /* libpython is in the process but not initialized */
        lib = RTLD_DEFAULT;
        snprintf(ps.libpython, sizeof ps.libpython, "(the libpython already loaded in the process)");
    } else {
        if (!ps.libpython[0]) {
            snprintf(err, esize, "no libpython is known: the host is not Python, %s names none and "
                     "TAKEOVER_FMU_LIBPYTHON is not set; set TAKEOVER_FMU_LIBPYTHON to the "
                     "libpython3.11.so of a Python 3.11 with numpy, scipy and attrs", ps.source);
            return 0;
        }
        if (!is_file(ps.libpython)) {
            snprintf(err, esize, "libpython not found: %s does not exist (%s); install Python 3.11 "
                     "with a shared libpython (numpy, scipy and attrs in its environment) and set "
                     "TAKEOVER_FMU_PYTHON to its python3.11 (or TAKEOVER_FMU_LIBPYTHON to its "
                     "libpython3.11.so, TAKEOVER_FMU_PYTHONHOME to its prefix and "
                     "TAKEOVER_FMU_SITE_PACKAGES to its site-packages)", ps.libpython,
                     getenv("TAKEOVER_FMU_LIBPYTHON") ? "from TAKEOVER_FMU_LIBPYTHON"
                                                      : "written at build time into resources/python.txt");
            return 0;
        }
        lib = dlopen(ps.libpython, RTLD_NOW | RTLD_GLOBAL);
        if (lib == NULL) {
            const char *why = dlerror();
            snprintf(err, esize, "cannot load libpython %s: %s; set TAKEOVER_FMU_LIBPYTHON to the "
                     "libpython3.11.so of a Python 3.11 for this machine", ps.libpython,
                     why ? why : "unknown error");
            return 0;
        }
        LOOKUP(lib, is_init, "Py_IsInitialized");
        if (is_init != NULL && is_init()) {
            g_python_ready = 1;
            return 1;
        }
    }
    if (!initialize_python(lib, &ps, ps.libpython, err, esize)) {
        /* once Py_InitializeEx ran, a second attempt in this process cannot do better */
        LOOKUP(lib, is_init, "Py_IsInitialized");
        if (is_init != NULL && is_init()) snprintf(g_python_error, sizeof g_python_error, "%s", err);
        return 0;
    }
    g_python_ready = 1;
    return 1;
}

/* pythonfmu's library is never really unloaded (it has STB_GNU_UNIQUE symbols, so dlclose
 * leaves it in memory), hence at exit() the process destroys its C++ statics (the
 * shared_ptr to its PyState) and only then runs its unload hook, which assigns to that
 * destroyed shared_ptr: a double free that corrupts the heap (valgrind: invalid read in
 * finalizePythonInterpreter; an abort at exit in about one run of five in a native host).
 * The hook is the exported finalizePythonInterpreter: called from an atexit handler that is
 * registered after the library was loaded, it runs before those static destructors, and the
 * hook finds a null pointer later. Instances still alive keep their own reference to the
 * PyState. The handler also runs when the front itself is dlclosed. */
typedef void FinalizeFn(void);

static void unload_inner(void)
{
    FinalizeFn *finalize = NULL;
    if (g_inner_handle == NULL) return;
    LOOKUP(g_inner_handle, finalize, "finalizePythonInterpreter");
    if (finalize != NULL) finalize();
    dlclose(g_inner_handle);
    g_inner_handle = NULL;
}

/* Load <dir>/<name without .so>_pythonfmu.so; called with g_lock held. */
static int ensure_inner(const char *dir, const char *file, char *err, size_t esize)
{
    char path[MAX_PATH * 2];
    size_t n = strlen(file), i;
    void *handle;
    InnerTable table;
    if (g_inner_handle != NULL) return 1;
    if (n > 3 && strcmp(file + n - 3, ".so") == 0) n -= 3;
    snprintf(path, sizeof path, "%s/%.*s_pythonfmu.so", dir, (int)n, file);
    if (!is_file(path)) {
        snprintf(err, esize, "the pythonfmu library %s is missing from the FMU (rebuild it with "
                 "build/build_fmus.py)", path);
        return 0;
    }
    handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        const char *why = dlerror();
        snprintf(err, esize, "cannot load the pythonfmu library %s: %s", path, why ? why : "?");
        return 0;
    }
    for (i = 0; i < N_INNER; i++) {
        table.ptr[i] = dlsym(handle, INNER_NAMES[i]);
        if (table.ptr[i] == NULL) {
            snprintf(err, esize, "the pythonfmu library %s does not export %s", path, INNER_NAMES[i]);
            dlclose(handle);
            return 0;
        }
    }
    g_inner = table;
    g_inner_handle = handle;
    atexit(unload_inner); /* after dlopen: see unload_inner */
    return 1;
}


/* ------------------------------------------------------------------ call wrapping */

static Front *enter(fmi2Component c, const char *fn)
{
    Front *f = (Front *)c;
    if (f == NULL) {
        fprintf(stderr, "[logStatusError] FMU: %s refused: the component is NULL\n", fn);
        return NULL;
    }
    if (f->magic != FRONT_MAGIC) {
        fprintf(stderr, "[logStatusError] FMU: %s refused: %p is not a component of this FMU "
                "(freed already?)\n", fn, c);
        return NULL;
    }
    if (f->dead) {
        FRONT_LOG(f, fmi2Error, "%s refused: the instance failed fatally in %s (pythonfmu has "
                  "released its Python object); only fmi2FreeInstance is possible now", fn, f->dead_in);
        return NULL;
    }
    f->worst = fmi2OK;
    return f;
}

static fmi2Status leave(Front *f, const char *fn, fmi2Status status)
{
    if (status == fmi2Fatal) {
        f->dead = 1;
        f->dead_in = fn;
    } else if (status <= fmi2Discard && f->worst >= fmi2Error) {
        status = fmi2Error; /* an error was logged: FMI wants fmi2Error, not OK or Discard */
    }
    return status;
}

static int sequence_error(Front *f, const char *fn, const char *what)
{
    FRONT_LOG(f, fmi2Error, "%s refused: %s (the instance is in state '%s')", fn, what,
              STATE_NAMES[f->state]);
    return 1;
}

static int null_arrays(Front *f, const char *fn, size_t n, const void *a, const void *b)
{
    if (n > 0 && (a == NULL || b == NULL)) {
        FRONT_LOG(f, fmi2Error, "%s refused: NULL array for %zu values", fn, n);
        return 1;
    }
    return 0;
}

#define ENTER(name) Front *f = enter(c, name); if (f == NULL) return fmi2Error
#define FORWARD(name, call) return leave(f, name, g_inner.fn.call)

/* ---------------------------------------------------------------- the FMI functions */

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    char dir[MAX_PATH], file[256], err[MAX_MSG];
    const char *name = instanceName ? instanceName : "";
    void *env = functions ? functions->componentEnvironment : NULL;
    Front *f;
    int ok;

    if (functions == NULL || functions->logger == NULL) {
        host_log(NULL, NULL, name, fmi2Error, "fmi2Instantiate refused: no callback functions "
                 "or no logger given");
        return NULL;
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate refused: the instance name is empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate refused: this FMU supports "
                 "co-simulation only (fmuType = %d)", (int)fmuType);
        return NULL;
    }
    if (fmuResourceLocation == NULL || fmuResourceLocation[0] == '\0') {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate refused: no resource location");
        return NULL;
    }
    if (fmuGUID == NULL) fmuGUID = "";
    if (!own_directory(dir, sizeof dir, file, sizeof file)) {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate failed: the FMU library cannot "
                 "find its own path (dladdr)");
        return NULL;
    }
    pthread_mutex_lock(&g_lock);
    ok = ensure_python(dir, err, sizeof err) && ensure_inner(dir, file, err, sizeof err);
    pthread_mutex_unlock(&g_lock);
    if (!ok) {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate failed: %s", err);
        return NULL;
    }
    f = calloc(1, sizeof *f);
    if (f == NULL || (f->name = strdup(instanceName)) == NULL) {
        free(f);
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate failed: out of memory");
        return NULL;
    }
    f->magic = FRONT_MAGIC;
    f->host = *functions;
    f->inner = *functions;
    f->inner.logger = front_logger;
    f->inner.componentEnvironment = f;
    f->logging_on = loggingOn;
    f->state = S_INSTANTIATED;
    if (loggingOn && g_python_info[0]) FRONT_LOG(f, fmi2OK, "%s", g_python_info);
    f->component = g_inner.fn.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                          &f->inner, visible, loggingOn);
    if (f->component == NULL) {
        FRONT_LOG(f, fmi2Error, "fmi2Instantiate failed: pythonfmu could not create the instance "
                  "(see the message before this one)");
        f->magic = 0;
        free(f->name);
        free(f);
        return NULL;
    }
    return f;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Front *f = (Front *)c;
    if (f == NULL) return;
    if (f->magic != FRONT_MAGIC) {
        fprintf(stderr, "[logStatusError] FMU: fmi2FreeInstance ignored: %p is not a component of "
                "this FMU (freed already?)\n", c);
        return;
    }
    /* After fmi2Fatal pythonfmu has released its Python objects already and its destructor
     * would release them again: its small C++ component is left alone (leaked) on purpose. */
    if (!f->dead) g_inner.fn.FreeInstance(f->component);
    f->magic = 0;
    free(f->name);
    free(f);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[])
{
    ENTER("fmi2SetDebugLogging");
    if (nCategories > 0 && categories == NULL) {
        FRONT_LOG(f, fmi2Error, "fmi2SetDebugLogging refused: NULL categories for %zu", nCategories);
        return fmi2Error;
    }
    f->logging_on = loggingOn;
    FORWARD("fmi2SetDebugLogging", SetDebugLogging(f->component, loggingOn, nCategories, categories));
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    ENTER("fmi2SetupExperiment");
    if (f->state != S_INSTANTIATED &&
        sequence_error(f, "fmi2SetupExperiment", "allowed only after fmi2Instantiate or fmi2Reset"))
        return fmi2Error;
    FORWARD("fmi2SetupExperiment", SetupExperiment(f->component, toleranceDefined, tolerance,
                                                   startTime, stopTimeDefined, stopTime));
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    fmi2Status s;
    ENTER("fmi2EnterInitializationMode");
    if (f->state != S_INSTANTIATED &&
        sequence_error(f, "fmi2EnterInitializationMode", "allowed only after fmi2Instantiate or fmi2Reset"))
        return fmi2Error;
    s = leave(f, "fmi2EnterInitializationMode", g_inner.fn.EnterInitializationMode(f->component));
    if (s <= fmi2Warning) f->state = S_INIT_MODE;
    return s;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    fmi2Status s;
    ENTER("fmi2ExitInitializationMode");
    if (f->state != S_INIT_MODE &&
        sequence_error(f, "fmi2ExitInitializationMode", "call fmi2EnterInitializationMode first"))
        return fmi2Error;
    /* on failure the instance stays in initialization mode: the facade allows fixing the
     * parameter and trying again */
    s = leave(f, "fmi2ExitInitializationMode", g_inner.fn.ExitInitializationMode(f->component));
    if (s <= fmi2Warning) f->state = S_STEP_COMPLETE;
    return s;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c)
{
    fmi2Status s;
    ENTER("fmi2Terminate");
    if (f->state != S_STEP_COMPLETE &&
        sequence_error(f, "fmi2Terminate", "allowed only after a successful fmi2ExitInitializationMode"))
        return fmi2Error;
    s = leave(f, "fmi2Terminate", g_inner.fn.Terminate(f->component));
    if (s <= fmi2Warning) f->state = S_TERMINATED;
    return s;
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    fmi2Status s;
    ENTER("fmi2Reset");
    s = leave(f, "fmi2Reset", g_inner.fn.Reset(f->component));
    if (s <= fmi2Warning) f->state = S_INSTANTIATED;
    return s;
}

#define GETSET(FN, MEMBER, TYPE, CONST)                                                      \
    EXPORT fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,           \
                         CONST TYPE value[])                                                  \
    {                                                                                          \
        ENTER(#FN);                                                                            \
        if (null_arrays(f, #FN, nvr, vr, value)) return fmi2Error;                            \
        FORWARD(#FN, MEMBER(f->component, vr, nvr, value));                                    \
    }

GETSET(fmi2GetReal, GetReal, fmi2Real, )
GETSET(fmi2GetInteger, GetInteger, fmi2Integer, )
GETSET(fmi2GetBoolean, GetBoolean, fmi2Boolean, )
GETSET(fmi2GetString, GetString, fmi2String, )
GETSET(fmi2SetReal, SetReal, fmi2Real, const)
GETSET(fmi2SetInteger, SetInteger, fmi2Integer, const)
GETSET(fmi2SetBoolean, SetBoolean, fmi2Boolean, const)
GETSET(fmi2SetString, SetString, fmi2String, const)

/* An FMU state is pythonfmu's (the whole Python instance) plus the front's place in the
 * call sequence when it was taken: a state set into an instance, a fresh one included,
 * brings the instance to that place (as the Reference FMUs do, whose state is the whole
 * ModelInstance). Serialised, the place is a 8-byte header before pythonfmu's bytes. */
#define STATE_MAGIC 0x54534b53u /* "SKST" */
static const char STATE_HEADER[4] = {'T', 'K', 'S', '1'};

typedef struct {
    unsigned magic;
    fmi2FMUstate inner;
    State state;
} FrontState;

static FrontState *front_state(Front *f, const char *fn, fmi2FMUstate state)
{
    FrontState *s = (FrontState *)state;
    if (s == NULL || s->magic != STATE_MAGIC) {
        FRONT_LOG(f, fmi2Error, "%s refused: %p is not an FMU state of this FMU (NULL, freed, or "
                  "not made by fmi2GetFMUstate / fmi2DeSerializeFMUstate)", fn, state);
        return NULL;
    }
    return s;
}

static fmi2Status wrap_state(Front *f, const char *fn, fmi2Status status, fmi2FMUstate inner,
                             State phase, fmi2FMUstate *state)
{
    FrontState *s;
    status = leave(f, fn, status);
    if (status > fmi2Warning) return status;
    s = (FrontState *)malloc(sizeof *s);
    if (s == NULL) {
        g_inner.fn.FreeFMUstate(f->component, &inner);
        FRONT_LOG(f, fmi2Error, "%s failed: out of memory", fn);
        return fmi2Error;
    }
    s->magic = STATE_MAGIC;
    s->inner = inner;
    s->state = phase;
    *state = (fmi2FMUstate)s;
    return status;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    fmi2FMUstate inner = NULL;
    fmi2Status status;
    ENTER("fmi2GetFMUstate");
    if (null_arrays(f, "fmi2GetFMUstate", 1, state, state)) return fmi2Error;
    status = g_inner.fn.GetFMUstate(f->component, &inner); /* before reading inner */
    return wrap_state(f, "fmi2GetFMUstate", status, inner, f->state, state);
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FrontState *s;
    fmi2Status status;
    ENTER("fmi2SetFMUstate");
    if ((s = front_state(f, "fmi2SetFMUstate", state)) == NULL) return fmi2Error;
    status = leave(f, "fmi2SetFMUstate", g_inner.fn.SetFMUstate(f->component, s->inner));
    if (status <= fmi2Warning) f->state = s->state;
    return status;
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FrontState *s;
    fmi2Status status;
    ENTER("fmi2FreeFMUstate");
    if (state == NULL || *state == NULL) return fmi2OK; /* nothing to free */
    if ((s = front_state(f, "fmi2FreeFMUstate", *state)) == NULL) return fmi2Error;
    status = leave(f, "fmi2FreeFMUstate", g_inner.fn.FreeFMUstate(f->component, &s->inner));
    s->magic = 0;
    free(s);
    *state = NULL;
    return status;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    FrontState *s;
    fmi2Status status;
    ENTER("fmi2SerializedFMUstateSize");
    if (size == NULL) {
        FRONT_LOG(f, fmi2Error, "fmi2SerializedFMUstateSize refused: NULL size");
        return fmi2Error;
    }
    if ((s = front_state(f, "fmi2SerializedFMUstateSize", state)) == NULL) return fmi2Error;
    status = leave(f, "fmi2SerializedFMUstateSize",
                   g_inner.fn.SerializedFMUstateSize(f->component, s->inner, size));
    if (status <= fmi2Warning) *size += 8;
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                        size_t size)
{
    FrontState *s;
    ENTER("fmi2SerializeFMUstate");
    if ((s = front_state(f, "fmi2SerializeFMUstate", state)) == NULL) return fmi2Error;
    if (size < 8 || bytes == NULL) {
        FRONT_LOG(f, fmi2Error, "fmi2SerializeFMUstate refused: a buffer of %zu bytes (NULL or "
                  "smaller than fmi2SerializedFMUstateSize says)", size);
        return fmi2Error;
    }
    memcpy(bytes, STATE_HEADER, 4);
    bytes[4] = (fmi2Byte)s->state;
    bytes[5] = bytes[6] = bytes[7] = 0;
    FORWARD("fmi2SerializeFMUstate", SerializeFMUstate(f->component, s->inner, bytes + 8, size - 8));
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state)
{
    fmi2FMUstate inner = NULL;
    fmi2Status status;
    ENTER("fmi2DeSerializeFMUstate");
    if (state == NULL || (size > 0 && bytes == NULL)) {
        FRONT_LOG(f, fmi2Error, "fmi2DeSerializeFMUstate refused: NULL state or buffer");
        return fmi2Error;
    }
    if (size < 8 || memcmp(bytes, STATE_HEADER, 4) != 0 || (unsigned char)bytes[4] > S_TERMINATED) {
        FRONT_LOG(f, fmi2Error, "fmi2DeSerializeFMUstate refused: %zu bytes that are not a "
                  "serialised state of this FMU (no TKS1 header)", size);
        return fmi2Error;
    }
    status = g_inner.fn.DeSerializeFMUstate(f->component, bytes + 8, size - 8, &inner);
    return wrap_state(f, "fmi2DeSerializeFMUstate", status, inner, (State)(unsigned char)bytes[4], state);
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                               size_t nUnknown, const fmi2ValueReference vKnown[],
                                               size_t nKnown, const fmi2Real dvKnown[],
                                               fmi2Real dvUnknown[])
{
    ENTER("fmi2GetDirectionalDerivative");
    FORWARD("fmi2GetDirectionalDerivative",
            GetDirectionalDerivative(f->component, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown));
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t nvr, const fmi2Integer order[],
                                              const fmi2Real value[])
{
    ENTER("fmi2SetRealInputDerivatives");
    FORWARD("fmi2SetRealInputDerivatives", SetRealInputDerivatives(f->component, vr, nvr, order, value));
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t nvr, const fmi2Integer order[],
                                               fmi2Real value[])
{
    ENTER("fmi2GetRealOutputDerivatives");
    FORWARD("fmi2GetRealOutputDerivatives", GetRealOutputDerivatives(f->component, vr, nvr, order, value));
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                             fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    ENTER("fmi2DoStep");
    if (f->state != S_STEP_COMPLETE &&
        sequence_error(f, "fmi2DoStep", f->state == S_TERMINATED ? "the instance was terminated"
                                                                 : "call fmi2ExitInitializationMode first"))
        return fmi2Error;
    FORWARD("fmi2DoStep", DoStep(f->component, currentCommunicationPoint, communicationStepSize,
                                 noSetFMUStatePriorToCurrentPoint));
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    ENTER("fmi2CancelStep");
    FORWARD("fmi2CancelStep", CancelStep(f->component));
}

#define STATUS_QUERY(FN, MEMBER, TYPE)                                                       \
    EXPORT fmi2Status FN(fmi2Component c, const fmi2StatusKind s, TYPE *value)                 \
    {                                                                                          \
        ENTER(#FN);                                                                            \
        if (null_arrays(f, #FN, 1, value, value)) return fmi2Error;                           \
        FORWARD(#FN, MEMBER(f->component, s, value));                                          \
    }

STATUS_QUERY(fmi2GetStatus, GetStatus, fmi2Status)
STATUS_QUERY(fmi2GetRealStatus, GetRealStatus, fmi2Real)
STATUS_QUERY(fmi2GetIntegerStatus, GetIntegerStatus, fmi2Integer)
STATUS_QUERY(fmi2GetBooleanStatus, GetBooleanStatus, fmi2Boolean)
STATUS_QUERY(fmi2GetStringStatus, GetStringStatus, fmi2String)
