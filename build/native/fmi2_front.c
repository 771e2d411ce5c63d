/* fmi2_front.c - the native library of the project's FMUs (FMI 2.0 co-simulation).
 *
 * Every FMU ships this library as binaries/linux64/<Model>.so; it is the whole bridge between
 * the host and the FMU's Python facade (a pythonfmu Fmi2Slave, see fmus/common/fmi.py):
 *
 *  1. it makes a Python interpreter available when the host is not Python: if Py_IsInitialized
 *     is already resolvable in the process (fmpy, libcosimpy, any Python host) nothing is
 *     done; otherwise libpython3.11 is loaded with RTLD_GLOBAL and initialized here, with
 *     the home and site-packages the build wrote into resources/python.txt (or those of the
 *     TAKEOVER_FMU_* environment variables), and the packages the FMUs import are checked;
 *  2. it creates the facade (the class named like the model, in the module that
 *     resources/slavemodule.txt names) and calls it through the CPython C API: the facade's
 *     methods are looked up once per instance, the GIL is taken once per call that needs
 *     Python, and Real values move directly between the host's arrays and the facade's value
 *     buffer (one float64 array by value reference): fmi2SetReal of inputs and fmi2GetReal of
 *     stored values do not call Python at all;
 *  3. it checks what the host hands over before Python sees it: NULL components and arrays,
 *     value references and their types, UTF-8 strings, the GUID, and the FMI 2.0
 *     co-simulation call sequence (a fixed parameter only before initialization ends);
 *  4. it passes the facade's messages to the host's logger: errors and fatal errors always,
 *     the others only with logging on; a call during which an error was logged returns
 *     fmi2Error (the facades refuse a bad value by logging an error), whatever loggingOn is.
 *
 * Nothing of Python's C API is linked: every Python function is looked up with dlsym, so the
 * library loads in any process, and it needs nothing of glibc newer than 2.17 (it is built
 * with zig cc for x86_64-linux-gnu.2.17, see build/native.py). See docs/native_hosts.md.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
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

/* ------------------------------------------------------------------- global state */

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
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
    save_thread(); /* every call into Python takes the GIL with PyGILState_Ensure */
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
    if (getenv("TAKEOVER_FMU_PYTHON") != NULL && *getenv("TAKEOVER_FMU_PYTHON")) {
        /* the user names an interpreter: it wins over python.txt, and a wrong one is an error */
        if (!discover_python(&ps)) {
            snprintf(err, esize, "TAKEOVER_FMU_PYTHON=%s is not a usable Python: running it to ask "
                     "for its libpython, home and site-packages failed, or it has no shared "
                     "libpython; set TAKEOVER_FMU_PYTHON to the python%s executable of an "
                     "installation (or venv) with numpy, scipy and attrs, or unset it",
                     getenv("TAKEOVER_FMU_PYTHON"), ps.version[0] ? ps.version : "3.11");
            return 0;
        }
    } else if (!getenv("TAKEOVER_FMU_LIBPYTHON") && !is_file(ps.libpython))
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


/* ------------------------------------------------------------- the Python C API, by name */

/* The opaque Python object; only pointers to it are handled. */
typedef struct PyObjectOpaque PyObject;

/* Every function of the C API the bridge calls, looked up once with dlsym (load_api). */
static struct {
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    PyObject *(*Import_ImportModule)(const char *);
    PyObject *(*Object_GetAttrString)(PyObject *, const char *);
    PyObject *(*Object_Call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*Object_CallNoArgs)(PyObject *);
    PyObject *(*Object_CallOneArg)(PyObject *, PyObject *);
    PyObject *(*Object_Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*Object_Str)(PyObject *);
    int (*Object_IsTrue)(PyObject *);
    int (*Sequence_Contains)(PyObject *, PyObject *);
    PyObject *(*Float_FromDouble)(double);
    PyObject *(*Long_FromLong)(long);
    long (*Long_AsLong)(PyObject *);
    ptrdiff_t (*Long_AsSsize_t)(PyObject *);
    void *(*Long_AsVoidPtr)(PyObject *);
    PyObject *(*Bool_FromLong)(long);
    PyObject *(*Unicode_FromString)(const char *);
    PyObject *(*Unicode_DecodeUTF8)(const char *, ptrdiff_t, const char *);
    const char *(*Unicode_AsUTF8)(PyObject *);
    PyObject *(*Unicode_Join)(PyObject *, PyObject *);
    PyObject *(*Bytes_FromStringAndSize)(const char *, ptrdiff_t);
    int (*Bytes_AsStringAndSize)(PyObject *, char **, ptrdiff_t *);
    PyObject *(*Tuple_New)(ptrdiff_t);
    PyObject *(*Tuple_GetItem)(PyObject *, ptrdiff_t);
    ptrdiff_t (*Tuple_Size)(PyObject *);
    PyObject *(*List_New)(ptrdiff_t);
    int (*List_SetItem)(PyObject *, ptrdiff_t, PyObject *);
    PyObject *(*List_GetItem)(PyObject *, ptrdiff_t);
    ptrdiff_t (*List_Size)(PyObject *);
    int (*List_Insert)(PyObject *, ptrdiff_t, PyObject *);
    int (*List_SetSlice)(PyObject *, ptrdiff_t, ptrdiff_t, PyObject *);
    PyObject *(*Dict_New)(void);
    int (*Dict_SetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*MemoryView_FromMemory)(char *, ptrdiff_t, int);
    PyObject *(*Err_Occurred)(void);
    void (*Err_Fetch)(PyObject **, PyObject **, PyObject **);
    void (*Err_NormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*Err_Clear)(void);
    int (*IsInitialized)(void);
} Py;

static const char *const PY_NAMES[] = {
    "Py_IncRef", "Py_DecRef", "PyGILState_Ensure", "PyGILState_Release", "PyImport_ImportModule",
    "PyObject_GetAttrString", "PyObject_Call", "PyObject_CallNoArgs", "PyObject_CallOneArg",
    "PyObject_Vectorcall", "PyObject_Str", "PyObject_IsTrue", "PySequence_Contains",
    "PyFloat_FromDouble", "PyLong_FromLong", "PyLong_AsLong", "PyLong_AsSsize_t",
    "PyLong_AsVoidPtr", "PyBool_FromLong", "PyUnicode_FromString", "PyUnicode_DecodeUTF8",
    "PyUnicode_AsUTF8", "PyUnicode_Join", "PyBytes_FromStringAndSize", "PyBytes_AsStringAndSize",
    "PyTuple_New", "PyTuple_GetItem", "PyTuple_Size", "PyList_New", "PyList_SetItem",
    "PyList_GetItem", "PyList_Size", "PyList_Insert", "PyList_SetSlice", "PyDict_New",
    "PyDict_SetItemString", "PyMemoryView_FromMemory", "PyErr_Occurred", "PyErr_Fetch",
    "PyErr_NormalizeException", "PyErr_Clear", "Py_IsInitialized",
};
#define N_PY (sizeof PY_NAMES / sizeof PY_NAMES[0])
#define PYBUF_READ 0x100
#define PYBUF_WRITE 0x200

static PyObject *g_none = NULL;            /* Python's None (from Py_BuildValue("")) */
static PyObject *g_format_exception = NULL; /* traceback.format_exception */

/* Look up the C API in the process (the host's Python, or the libpython loaded with
 * RTLD_GLOBAL); called once, with g_lock held and an initialized interpreter. */
static int load_api(char *err, size_t esize)
{
    void **slot = (void **)&Py;
    PyObject *(*build_value)(const char *, ...);
    PyObject *traceback;
    size_t i;
    int gil;
    if (g_none != NULL) return 1;
    if (sizeof Py != N_PY * sizeof(void *)) { /* the table and its names in step */
        snprintf(err, esize, "internal error: the Python API table has %zu names for %zu slots",
                 N_PY, sizeof Py / sizeof(void *));
        return 0;
    }
    for (i = 0; i < N_PY; i++) {
        if ((slot[i] = dlsym(RTLD_DEFAULT, PY_NAMES[i])) == NULL) {
            snprintf(err, esize, "the Python in this process does not export %s (a Python 3.11 "
                     "C API is needed)", PY_NAMES[i]);
            return 0;
        }
    }
    LOOKUP(RTLD_DEFAULT, build_value, "Py_BuildValue");
    if (build_value == NULL) {
        snprintf(err, esize, "the Python in this process does not export Py_BuildValue");
        return 0;
    }
    gil = Py.GILState_Ensure();
    g_none = build_value("");
    traceback = Py.Import_ImportModule("traceback");
    if (traceback != NULL) {
        g_format_exception = Py.Object_GetAttrString(traceback, "format_exception");
        Py.DecRef(traceback);
    }
    if (g_format_exception == NULL) Py.Err_Clear();
    Py.GILState_Release(gil);
    return g_none != NULL;
}

/* ------------------------------------------------------------ the per-instance struct */

typedef enum { S_INSTANTIATED, S_INIT_MODE, S_STEP_COMPLETE, S_TERMINATED } State;

static const char *const STATE_NAMES[] = {"instantiated", "initialization mode", "step complete",
                                          "terminated"};

/* The kind of a value reference, as the facade's _fmi_bridge() reports it (fmus/common/fmi.py,
 * KIND_*), and the flag of a parameter that is fixed after initialization. */
enum { K_NONE, K_REAL_INPUT, K_REAL_STORED, K_REAL_COMPUTED, K_REAL_PARAMETER, K_INTEGER,
       K_BOOLEAN, K_STRING, N_KINDS };
#define K_FIXED 0x10
#define KIND(k) ((k) & 0x0f)
#define IS_REAL(k) (KIND(k) >= K_REAL_INPUT && KIND(k) <= K_REAL_PARAMETER)
static const char *const KIND_NAMES[] = {"no variable", "a Real input", "a Real output",
                                         "a Real output", "a Real parameter", "an Integer",
                                         "a Boolean", "a String"};

/* The facade's methods the bridge calls, looked up once per instance. */
enum { M_SETUP, M_ENTER, M_EXIT, M_DO_STEP, M_TERMINATE, M_REFRESH, M_SET_REALS, M_SET_INTS,
       M_SET_BOOLS, M_SET_STRINGS, M_GET_INTS, M_GET_BOOLS, M_GET_STRINGS, M_GET_STATE,
       M_SET_STATE, M_TO_BYTES, M_FROM_BYTES, N_METHODS };
static const char *const METHOD_NAMES[N_METHODS] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "_fmi_refresh", "_fmi_set_reals", "_fmi_set_ints", "_fmi_set_bools",
    "_fmi_set_strings", "_fmi_get_ints", "_fmi_get_bools", "_fmi_get_strings",
    "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes",
};

typedef struct {
    unsigned magic;
    fmi2CallbackFunctions host; /* the host's callbacks, as given */
    char *name;
    char model[256];              /* the model identifier: the facade's class */
    char resources[MAX_PATH + 32]; /* the FMU's resources folder */
    int visible;
    int logging_on;
    State state;
    fmi2Status worst; /* the worst status logged during the current call */
    /* the facade */
    PyObject *instance;           /* the Fmi2Slave */
    PyObject *queue;              /* its log_queue (a list of pythonfmu LogMsg) */
    PyObject *buffer;             /* its value buffer (held: values points into it) */
    PyObject *method[N_METHODS];  /* its bound methods */
    PyObject *strings;            /* the list behind the last fmi2GetString */
    double *values;               /* n Real slots by value reference, then the input generation */
    size_t n;                     /* number of value references */
    unsigned char *kinds;         /* n kinds */
    char *names_text;             /* the variable names, '\0'-separated, for messages */
    const char **names;           /* n pointers into names_text */
    int has_computed;             /* some Real output is computed by a getter */
} Front;

#define FRONT_LOG(f, s, ...) host_log(&(f)->host, (f)->host.componentEnvironment, (f)->name, s, __VA_ARGS__)

/* A message of the FMU (the facade's or the front's own): it raises the call's status, and it
 * reaches the host's logger if it is an error or fatal, or if logging is on. */
static void front_log(Front *f, fmi2Status status, const char *category, const char *msg)
{
    if (status > f->worst && status != fmi2Pending) f->worst = status;
    if (f->host.logger == NULL || (status < fmi2Error && !f->logging_on)) return;
    forward(f->host.logger, f->host.componentEnvironment, f->name, status,
            category && category[0] ? category : status_category(status), msg);
}

static void front_logf(Front *f, fmi2Status status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static void front_logf(Front *f, fmi2Status status, const char *fmt, ...)
{
    char msg[MAX_MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    front_log(f, status, NULL, msg);
}

/* --------------------------------------------------------------- calling the facade */

/* The pending Python exception as text (its traceback), cleared; GIL held. */
static void exception_text(char *out, size_t size, char *module_missing, size_t msize)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL, *lines = NULL, *text = NULL;
    const char *s = NULL;
    out[0] = '\0';
    if (module_missing) module_missing[0] = '\0';
    if (Py.Err_Occurred() == NULL) return;
    Py.Err_Fetch(&type, &value, &tb);
    Py.Err_NormalizeException(&type, &value, &tb);
    if (g_format_exception != NULL && type != NULL) {
        PyObject *args[3] = {type, value ? value : g_none, tb ? tb : g_none};
        PyObject *empty = Py.Unicode_FromString("");
        lines = Py.Object_Vectorcall(g_format_exception, args, 3, NULL);
        if (lines != NULL && empty != NULL) text = Py.Unicode_Join(empty, lines);
        if (empty) Py.DecRef(empty);
    }
    if (text == NULL && value != NULL) { Py.Err_Clear(); text = Py.Object_Str(value); }
    if (text != NULL) s = Py.Unicode_AsUTF8(text);
    snprintf(out, size, "%s", s ? s : "(an exception that cannot be shown)");
    if (module_missing && value != NULL) { /* ModuleNotFoundError: the module's name */
        PyObject *name = Py.Object_GetAttrString(value, "name");
        const char *n = name && name != g_none ? Py.Unicode_AsUTF8(name) : NULL;
        if (n) snprintf(module_missing, msize, "%s", n);
        if (name) Py.DecRef(name);
    }
    Py.Err_Clear();
    if (lines) Py.DecRef(lines);
    if (text) Py.DecRef(text);
    if (type) Py.DecRef(type);
    if (value) Py.DecRef(value);
    if (tb) Py.DecRef(tb);
}

/* Pass the facade's queued messages to front_log; GIL held. */
static void drain_log(Front *f)
{
    ptrdiff_t i, n = 0;
    if (f->queue == NULL || (n = Py.List_Size(f->queue)) <= 0) {
        if (n < 0) Py.Err_Clear();
        return;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = Py.List_GetItem(f->queue, i); /* borrowed */
        PyObject *status = item ? Py.Object_GetAttrString(item, "status") : NULL;
        PyObject *category = item ? Py.Object_GetAttrString(item, "category") : NULL;
        PyObject *msg = item ? Py.Object_GetAttrString(item, "msg") : NULL;
        PyObject *text = msg ? Py.Object_Str(msg) : NULL;
        long s = status ? Py.Long_AsLong(status) : (long)fmi2Error;
        const char *c = category && category != g_none ? Py.Unicode_AsUTF8(category) : NULL;
        const char *m = text ? Py.Unicode_AsUTF8(text) : NULL;
        Py.Err_Clear();
        front_log(f, (s >= fmi2OK && s <= fmi2Fatal) ? (fmi2Status)s : fmi2Error, c,
                  m ? m : "(a message that cannot be shown)");
        if (status) Py.DecRef(status);
        if (category) Py.DecRef(category);
        if (msg) Py.DecRef(msg);
        if (text) Py.DecRef(text);
    }
    if (Py.List_SetSlice(f->queue, 0, n, NULL) != 0) Py.Err_Clear();
}

/* Call a facade method with nargs arguments (references stolen); the result (new reference)
 * or NULL after logging the exception as an error. Then the queued messages; GIL held. */
static PyObject *call(Front *f, const char *fn, int m, PyObject **args, size_t nargs)
{
    PyObject *result;
    size_t i;
    int ok = 1;
    for (i = 0; i < nargs; i++) ok = ok && args[i] != NULL;
    result = ok ? Py.Object_Vectorcall(f->method[m], args, nargs, NULL) : NULL;
    for (i = 0; i < nargs; i++) if (args[i]) Py.DecRef(args[i]);
    drain_log(f);
    if (result == NULL) {
        char text[MAX_MSG];
        exception_text(text, sizeof text, NULL, 0);
        front_logf(f, fmi2Error, "%s failed: %s.%s raised %s", fn, f->name, METHOD_NAMES[m], text);
    }
    return result;
}

/* A memoryview of n items of `size` bytes at p (PYBUF_READ or PYBUF_WRITE); Python casts it. */
static PyObject *view(const void *p, size_t n, size_t size, int flags)
{
    static char empty[8];
    return Py.MemoryView_FromMemory(n ? (char *)p : empty, (ptrdiff_t)(n * size), flags);
}

/* The status of a call: fmi2Error when an error was logged during it */
static fmi2Status status_of(Front *f, fmi2Status s)
{
    return (s < fmi2Error && f->worst >= fmi2Error) ? fmi2Error : s;
}

/* ------------------------------------------------------------ creating the facade */

static void release_facade(Front *f)
{
    int i;
    for (i = 0; i < N_METHODS; i++) if (f->method[i]) { Py.DecRef(f->method[i]); f->method[i] = NULL; }
    if (f->strings) { Py.DecRef(f->strings); f->strings = NULL; }
    if (f->queue) { Py.DecRef(f->queue); f->queue = NULL; }
    if (f->buffer) { Py.DecRef(f->buffer); f->buffer = NULL; }
    if (f->instance) { Py.DecRef(f->instance); f->instance = NULL; }
    free(f->kinds); free(f->names); free(f->names_text);
    f->kinds = NULL; f->names = NULL; f->names_text = NULL;
    f->values = NULL;
    f->n = 0;
    f->has_computed = 0;
}

/* Take the facade's _fmi_bridge() tuple: (address, count, kinds, names, buffer). */
static int bind_bridge(Front *f, PyObject *bridge, char *err, size_t esize)
{
    PyObject *kinds, *names;
    char *k = NULL, *nm = NULL;
    ptrdiff_t nk = 0, nn = 0, count;
    size_t i, j;
    if (Py.Tuple_Size(bridge) != 5 || (kinds = Py.Tuple_GetItem(bridge, 2)) == NULL ||
        (names = Py.Tuple_GetItem(bridge, 3)) == NULL ||
        Py.Bytes_AsStringAndSize(kinds, &k, &nk) != 0 || Py.Bytes_AsStringAndSize(names, &nm, &nn) != 0) {
        Py.Err_Clear();
        snprintf(err, esize, "the facade's _fmi_bridge() is not (address, count, kinds, names, buffer)");
        return 0;
    }
    f->values = (double *)Py.Long_AsVoidPtr(Py.Tuple_GetItem(bridge, 0));
    count = Py.Long_AsSsize_t(Py.Tuple_GetItem(bridge, 1));
    if (f->values == NULL || count < 0 || count != nk) {
        Py.Err_Clear();
        snprintf(err, esize, "the facade's _fmi_bridge() gives %zd kinds for %zd variables", nk, count);
        return 0;
    }
    f->n = (size_t)count;
    f->kinds = malloc(f->n + 1);
    f->names = malloc((f->n + 1) * sizeof *f->names);
    f->names_text = malloc((size_t)nn + 1);
    if (!f->kinds || !f->names || !f->names_text) {
        snprintf(err, esize, "out of memory");
        return 0;
    }
    memcpy(f->kinds, k, f->n);
    memcpy(f->names_text, nm, (size_t)nn);
    f->names_text[nn] = '\0';
    for (i = 0, j = 0; i < f->n; i++) { /* split "a\nb\n..." in place */
        f->names[i] = f->names_text + j;
        while (f->names_text[j] && f->names_text[j] != '\n') j++;
        if (f->names_text[j]) f->names_text[j++] = '\0';
        if (KIND(f->kinds[i]) == K_REAL_COMPUTED) f->has_computed = 1;
        if (KIND(f->kinds[i]) >= N_KINDS) f->kinds[i] = K_NONE;
    }
    f->buffer = Py.Tuple_GetItem(bridge, 4);
    Py.IncRef(f->buffer);
    return 1;
}

/* Create the facade: import the module of resources/slavemodule.txt, instantiate the class
 * named like the model with pythonfmu's keyword arguments, look up its methods and buffer.
 * GIL held. Returns 1, or 0 with err filled in. */
static int create_facade(Front *f, const char *resources, const char *model, int visible,
                         char *err, size_t esize)
{
    char line[512], path[MAX_PATH + 32], text[MAX_MSG], missing[256];
    PyObject *sys = NULL, *sys_path = NULL, *dir = NULL, *module = NULL, *cls = NULL;
    PyObject *args = NULL, *kwargs = NULL, *bridge = NULL, *bridge_fn = NULL;
    FILE *fp;
    int i, ok = 0;

    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    if ((fp = fopen(path, "r")) == NULL || fgets(line, sizeof line, fp) == NULL) {
        if (fp) fclose(fp);
        snprintf(err, esize, "%s cannot be read (the FMU is incomplete: rebuild it)", path);
        return 0;
    }
    fclose(fp);
    trim(line);
    /* the FMU's code: its resources folder first on sys.path (once) */
    if ((sys = Py.Import_ImportModule("sys")) == NULL ||
        (sys_path = Py.Object_GetAttrString(sys, "path")) == NULL ||
        (dir = Py.Unicode_FromString(resources)) == NULL) goto python_error;
    if (Py.Sequence_Contains(sys_path, dir) == 0 && Py.List_Insert(sys_path, 0, dir) != 0) goto python_error;
    if ((module = Py.Import_ImportModule(line)) == NULL) {
        exception_text(text, sizeof text, missing, sizeof missing);
        if (missing[0])
            snprintf(err, esize, "the FMU's Python code needs the package '%s', which the Python in "
                     "use does not have (pip install %s in that Python's environment, or set "
                     "TAKEOVER_FMU_PYTHON to a python3.11 that has numpy, scipy and attrs): %s",
                     missing, missing, text);
        else
            snprintf(err, esize, "importing the FMU's module %s failed: %s", line, text);
        goto done;
    }
    if ((cls = Py.Object_GetAttrString(module, model)) == NULL) goto python_error;
    if ((args = Py.Tuple_New(0)) == NULL || (kwargs = Py.Dict_New()) == NULL) goto python_error;
    {
        PyObject *name = Py.Unicode_FromString(f->name), *res = Py.Unicode_FromString(resources);
        PyObject *vis = Py.Bool_FromLong(visible);
        int bad = !name || !res || !vis || Py.Dict_SetItemString(kwargs, "instance_name", name) ||
                  Py.Dict_SetItemString(kwargs, "resources", res) ||
                  Py.Dict_SetItemString(kwargs, "visible", vis);
        if (name) Py.DecRef(name);
        if (res) Py.DecRef(res);
        if (vis) Py.DecRef(vis);
        if (bad) goto python_error;
    }
    if ((f->instance = Py.Object_Call(cls, args, kwargs)) == NULL) goto python_error;
    for (i = 0; i < N_METHODS; i++)
        if ((f->method[i] = Py.Object_GetAttrString(f->instance, METHOD_NAMES[i])) == NULL) goto python_error;
    if ((f->queue = Py.Object_GetAttrString(f->instance, "log_queue")) == NULL) goto python_error;
    if ((bridge_fn = Py.Object_GetAttrString(f->instance, "_fmi_bridge")) == NULL ||
        (bridge = Py.Object_CallNoArgs(bridge_fn)) == NULL) goto python_error;
    ok = bind_bridge(f, bridge, err, esize);
    drain_log(f); /* what the constructor logged */
    goto done;

python_error:
    exception_text(text, sizeof text, NULL, 0);
    snprintf(err, esize, "creating the Python facade %s (module %s) failed: %s", model, line, text);
done:
    if (!ok) release_facade(f);
    if (sys) Py.DecRef(sys);
    if (sys_path) Py.DecRef(sys_path);
    if (dir) Py.DecRef(dir);
    if (module) Py.DecRef(module);
    if (cls) Py.DecRef(cls);
    if (args) Py.DecRef(args);
    if (kwargs) Py.DecRef(kwargs);
    if (bridge) Py.DecRef(bridge);
    if (bridge_fn) Py.DecRef(bridge_fn);
    return ok;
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
    if (f->instance == NULL) { /* a failed fmi2Reset */
        front_logf(f, fmi2Error, "%s refused: the instance has no facade (fmi2Reset failed); only "
                   "fmi2FreeInstance is possible now", fn);
        return NULL;
    }
    f->worst = fmi2OK;
    return f;
}

static int sequence_error(Front *f, const char *fn, const char *what)
{
    front_logf(f, fmi2Error, "%s refused: %s (the instance is in state '%s')", fn, what,
               STATE_NAMES[f->state]);
    return 1;
}

static int null_arrays(Front *f, const char *fn, size_t n, const void *a, const void *b)
{
    if (n > 0 && (a == NULL || b == NULL)) {
        front_logf(f, fmi2Error, "%s refused: NULL array for %zu values", fn, n);
        return 1;
    }
    return 0;
}

/* A double as Python writes it (the shortest text that reads back the same, "1.0" not "1"),
 * so that a message shows the value as the facade's own messages do */
static void real_text(char *out, size_t size, double x)
{
    int precision;
    for (precision = 1; precision < 17; precision++) {
        snprintf(out, size, "%.*g", precision, x);
        if (strtod(out, NULL) == x) break;
    }
    if (precision == 17) snprintf(out, size, "%.17g", x);
    if (isfinite(x) && strpbrk(out, ".e") == NULL && strlen(out) + 3 < size) strcat(out, ".0");
}

/* Value i of a set's array, as text for a message ('d' Real, 'i' Integer/Boolean, 's' String) */
static void value_text(char *out, size_t size, const void *values, char type, size_t i)
{
    char real[40];
    if (type == 'd') {
        real_text(real, sizeof real, ((const double *)values)[i]);
        snprintf(out, size, "value %s", real);
    }
    else if (type == 'i') snprintf(out, size, "value %d", ((const int *)values)[i]);
    else if (type == 's' && ((const char *const *)values)[i] != NULL)
        snprintf(out, size, "value '%.200s'", ((const char *const *)values)[i]);
    else snprintf(out, size, "the value");
}

/* Check the value references of a get or set of type `want` (a Real is any of the Real kinds);
 * on a bad one log why and return 0: the call then changes nothing. A set of a fixed
 * parameter after initialization is refused too. `values`/`type` (a set's array and its
 * value_text type, or NULL/0) let a message show the value refused. */
static int check_refs(Front *f, const char *fn, const fmi2ValueReference vr[], size_t nvr, int want,
                      const void *values, char type)
{
    int setting = values != NULL;
    char shown[256];
    size_t i;
    for (i = 0; i < nvr; i++) {
        unsigned char k = vr[i] < f->n ? f->kinds[vr[i]] : K_NONE;
        int ok = want == K_REAL_INPUT ? IS_REAL(k) : KIND(k) == want;
        int output = setting && (KIND(k) == K_REAL_STORED || KIND(k) == K_REAL_COMPUTED);
        int fixed = setting && (k & K_FIXED) && f->state >= S_STEP_COMPLETE;
        if (setting && (!ok || output || fixed)) /* the text only for a message: it is slow */
            value_text(shown, sizeof shown, values, type, i);
        if (!ok) {
            if (vr[i] >= f->n)
                front_logf(f, fmi2Error, "%s refused: value reference %u is no variable of this FMU "
                           "(it has 0 to %zu)%s%s; nothing was %s", fn, vr[i], f->n - 1,
                           setting ? ", " : "", setting ? shown : "", setting ? "set" : "read");
            else
                front_logf(f, fmi2Error, "%s refused: value reference %u is %s, %s%s%s; nothing was %s", fn,
                           vr[i], f->names[vr[i]], KIND_NAMES[KIND(k)], setting ? ", " : "",
                           setting ? shown : "", setting ? "set" : "read");
            return 0;
        }
        if (output) {
            front_logf(f, fmi2Error, "%s refused: %s (value reference %u) is an output, it cannot be "
                       "set (%s); nothing was set", fn, f->names[vr[i]], vr[i], shown);
            return 0;
        }
        if (fixed) {
            if (KIND(k) == K_REAL_PARAMETER)
                front_logf(f, fmi2Error, "%s refused: %s is a fixed parameter, settable only before "
                           "fmi2ExitInitializationMode (%s not set, the value in use stays %.17g); "
                           "nothing was set", fn, f->names[vr[i]], shown, f->values[vr[i]]);
            else
                front_logf(f, fmi2Error, "%s refused: %s is a fixed parameter, settable only before "
                           "fmi2ExitInitializationMode (%s not set, the value in use is unchanged); "
                           "nothing was set", fn, f->names[vr[i]], shown);
            return 0;
        }
    }
    return 1;
}

#define ENTER(name) Front *f = enter(c, name); if (f == NULL) return fmi2Error

/* Call a facade method with up to 3 float arguments (None where not defined) whose result
 * only says ok (or, for do_step, False: refused). The GIL is taken once. */
static fmi2Status simple_call(Front *f, const char *fn, int m, const double *d, const int *defined,
                              size_t nargs, int result_matters)
{
    fmi2Status s = fmi2OK;
    PyObject *args[3], *r;
    size_t i;
    int gil = Py.GILState_Ensure();
    for (i = 0; i < nargs && i < 3; i++) {
        if (defined == NULL || defined[i]) args[i] = Py.Float_FromDouble(d[i]);
        else { Py.IncRef(g_none); args[i] = g_none; }
    }
    r = call(f, fn, m, args, nargs);
    if (r == NULL) s = fmi2Error;
    else {
        if (result_matters && !Py.Object_IsTrue(r)) s = fmi2Discard;
        Py.DecRef(r);
    }
    Py.Err_Clear();
    Py.GILState_Release(gil);
    return status_of(f, s);
}

/* ---------------------------------------------------------------- the FMI functions */

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

/* Not an FMI function: marks this library as the project's front, which takes the GIL itself
 * (PyGILState_Ensure) in every call that needs Python and never waits for another thread. A
 * Python host may therefore call it with the GIL held, sparing the release and the re-take
 * around each call (takeover/engine/master.py does, see docs/native_hosts.md). */
EXPORT int takeover_front_takes_the_gil(void) { return 1; }

/* The guid attribute of <dir>/../../modelDescription.xml (the extracted FMU), or "" */
static void own_guid(const char *dir, char *guid, size_t size)
{
    char path[MAX_PATH + 64], buf[4096];
    const char *p, *end;
    size_t n;
    FILE *fp;
    guid[0] = '\0';
    snprintf(path, sizeof path, "%s/../../modelDescription.xml", dir);
    if ((fp = fopen(path, "r")) == NULL) return;
    n = fread(buf, 1, sizeof buf - 1, fp); /* the root element comes first */
    fclose(fp);
    buf[n] = '\0';
    if ((p = strstr(buf, " guid=\"")) == NULL) return;
    p += 7;
    if ((end = strchr(p, '"')) != NULL && (size_t)(end - p) < size) {
        memcpy(guid, p, (size_t)(end - p));
        guid[end - p] = '\0';
    }
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    char dir[MAX_PATH], file[256], err[MAX_MSG * 2], guid[128], resources[MAX_PATH + 32];
    const char *name = instanceName ? instanceName : "";
    void *env = functions ? functions->componentEnvironment : NULL;
    Front *f;
    size_t n;
    int ok, gil;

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
    if (!own_directory(dir, sizeof dir, file, sizeof file)) {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate failed: the FMU library cannot "
                 "find its own path (dladdr)");
        return NULL;
    }
    own_guid(dir, guid, sizeof guid);
    if (guid[0] && (fmuGUID == NULL || strcmp(fmuGUID, guid) != 0)) {
        host_log(functions, env, name, fmi2Error, "fmi2Instantiate refused: the GUID %s is not this "
                 "FMU's (%s, from its modelDescription.xml): the host read another FMU's model "
                 "description", fmuGUID ? fmuGUID : "(NULL)", guid);
        return NULL;
    }
    pthread_mutex_lock(&g_lock);
    ok = ensure_python(dir, err, sizeof err) && load_api(err, sizeof err);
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
    f->logging_on = loggingOn;
    f->state = S_INSTANTIATED;
    if (g_python_info[0]) front_log(f, fmi2OK, "logDebug", g_python_info); /* with logging on */
    /* the model identifier is the library's name; the resources are next to binaries/ */
    n = strlen(file);
    if (n > 3 && strcmp(file + n - 3, ".so") == 0) file[n - 3] = '\0';
    snprintf(resources, sizeof resources, "%s/../../resources", dir);
    if (realpath(resources, err) != NULL) snprintf(resources, sizeof resources, "%s", err);
    snprintf(f->model, sizeof f->model, "%s", file);
    snprintf(f->resources, sizeof f->resources, "%s", resources);
    f->visible = visible;
    gil = Py.GILState_Ensure();
    ok = create_facade(f, f->resources, f->model, visible, err, sizeof err);
    Py.GILState_Release(gil);
    if (!ok) {
        front_logf(f, fmi2Error, "fmi2Instantiate failed: %s", err);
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
    if (Py.IsInitialized()) { /* (at the exit of a Python host the interpreter may be gone) */
        int gil = Py.GILState_Ensure();
        release_facade(f);
        Py.GILState_Release(gil);
    }
    f->magic = 0;
    free(f->name);
    free(f);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[])
{
    ENTER("fmi2SetDebugLogging");
    if (nCategories > 0 && categories == NULL) {
        front_logf(f, fmi2Error, "fmi2SetDebugLogging refused: NULL categories for %zu", nCategories);
        return fmi2Error;
    }
    f->logging_on = loggingOn; /* categories: all or none (errors always) */
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    double d[3];
    int defined[3] = {1, 0, 0};
    ENTER("fmi2SetupExperiment");
    if (f->state != S_INSTANTIATED &&
        sequence_error(f, "fmi2SetupExperiment", "allowed only after fmi2Instantiate or fmi2Reset"))
        return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        front_logf(f, fmi2Error, "fmi2SetupExperiment refused: startTime = %g, stopTime = %g%s", startTime,
                   stopTime, stopTimeDefined ? " (must be finite, stopTime >= startTime)" : " (must be finite)");
        return fmi2Error;
    }
    d[0] = startTime, d[1] = stopTime, d[2] = tolerance;
    defined[1] = stopTimeDefined, defined[2] = toleranceDefined;
    return simple_call(f, "fmi2SetupExperiment", M_SETUP, d, defined, 3, 0);
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    fmi2Status s;
    ENTER("fmi2EnterInitializationMode");
    if (f->state != S_INSTANTIATED &&
        sequence_error(f, "fmi2EnterInitializationMode", "allowed only after fmi2Instantiate or fmi2Reset"))
        return fmi2Error;
    s = simple_call(f, "fmi2EnterInitializationMode", M_ENTER, NULL, NULL, 0, 0);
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
    s = simple_call(f, "fmi2ExitInitializationMode", M_EXIT, NULL, NULL, 0, 0);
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
    s = simple_call(f, "fmi2Terminate", M_TERMINATE, NULL, NULL, 0, 0);
    if (s <= fmi2Warning) f->state = S_TERMINATED;
    return s;
}

/* fmi2Reset: a new facade, as after fmi2Instantiate (pythonfmu's meaning of reset) */
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    char err[MAX_MSG * 2];
    int gil, ok;
    ENTER("fmi2Reset");
    gil = Py.GILState_Ensure();
    release_facade(f);
    ok = create_facade(f, f->resources, f->model, f->visible, err, sizeof err);
    Py.GILState_Release(gil);
    if (!ok) {
        front_logf(f, fmi2Error, "fmi2Reset failed: %s", err);
        return fmi2Error;
    }
    f->state = S_INSTANTIATED;
    return status_of(f, fmi2OK);
}

/* fmi2GetReal: stored values straight from the facade's buffer; computed outputs refreshed
 * into it first by one call of the facade's _fmi_refresh (the only call into Python). */
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              fmi2Real value[])
{
    size_t i;
    int refresh = 0;
    ENTER("fmi2GetReal");
    if (null_arrays(f, "fmi2GetReal", nvr, vr, value)) return fmi2Error;
    if (!check_refs(f, "fmi2GetReal", vr, nvr, K_REAL_INPUT, NULL, 0)) return fmi2Error;
    if (f->has_computed)
        for (i = 0; i < nvr && !refresh; i++) refresh = KIND(f->kinds[vr[i]]) == K_REAL_COMPUTED;
    if (refresh) {
        int gil = Py.GILState_Ensure();
        PyObject *r = call(f, "fmi2GetReal", M_REFRESH, NULL, 0);
        if (r) Py.DecRef(r);
        Py.GILState_Release(gil);
        if (r == NULL) return fmi2Error;
    }
    for (i = 0; i < nvr; i++) value[i] = f->values[vr[i]];
    return status_of(f, fmi2OK);
}

/* fmi2SetReal: inputs straight into the facade's buffer (and its input generation counted up,
 * so that a cached computed output is recomputed); parameters through the facade, which
 * checks them. */
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Real value[])
{
    size_t i;
    int only_inputs = 1;
    ENTER("fmi2SetReal");
    if (null_arrays(f, "fmi2SetReal", nvr, vr, value)) return fmi2Error;
    if (!check_refs(f, "fmi2SetReal", vr, nvr, K_REAL_INPUT, value, 'd')) return fmi2Error;
    for (i = 0; i < nvr && only_inputs; i++) only_inputs = KIND(f->kinds[vr[i]]) == K_REAL_INPUT;
    if (only_inputs) {
        for (i = 0; i < nvr; i++) f->values[vr[i]] = value[i];
        f->values[f->n] += 1.0;
        return fmi2OK;
    } else {
        int gil = Py.GILState_Ensure();
        PyObject *args[2] = {view(vr, nvr, sizeof *vr, PYBUF_READ), view(value, nvr, sizeof *value, PYBUF_READ)};
        PyObject *r = call(f, "fmi2SetReal", M_SET_REALS, args, 2);
        if (r) Py.DecRef(r);
        Py.GILState_Release(gil);
        return status_of(f, r ? fmi2OK : fmi2Error);
    }
}

/* fmi2Get/SetInteger and fmi2Get/SetBoolean: the facade reads (set) or writes into (get) a
 * memoryview of the host's array; a set's values are checked against the variables first */
static fmi2Status int_values(Front *f, const char *fn, int kind, int m, const fmi2ValueReference vr[],
                             size_t nvr, int value[], int setting)
{
    int gil;
    PyObject *args[2], *r;
    if (null_arrays(f, fn, nvr, vr, value)) return fmi2Error;
    if (!check_refs(f, fn, vr, nvr, kind, setting ? value : NULL, setting ? 'i' : 0)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    gil = Py.GILState_Ensure();
    args[0] = view(vr, nvr, sizeof *vr, PYBUF_READ);
    args[1] = view(value, nvr, sizeof *value, setting ? PYBUF_READ : PYBUF_WRITE);
    r = call(f, fn, m, args, 2);
    if (r) Py.DecRef(r);
    Py.GILState_Release(gil);
    return status_of(f, r ? fmi2OK : fmi2Error);
}

static fmi2Status get_ints(Front *f, const char *fn, int kind, int m, const fmi2ValueReference vr[],
                           size_t nvr, int value[])
{
    return int_values(f, fn, kind, m, vr, nvr, value, 0);
}

static fmi2Status set_ints(Front *f, const char *fn, int kind, int m, const fmi2ValueReference vr[],
                           size_t nvr, const int value[])
{
    return int_values(f, fn, kind, m, vr, nvr, (int *)value, 1); /* only read: a PYBUF_READ view */
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Integer value[])
{
    ENTER("fmi2GetInteger");
    return get_ints(f, "fmi2GetInteger", K_INTEGER, M_GET_INTS, vr, nvr, value);
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Boolean value[])
{
    ENTER("fmi2GetBoolean");
    return get_ints(f, "fmi2GetBoolean", K_BOOLEAN, M_GET_BOOLS, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[])
{
    ENTER("fmi2SetInteger");
    return set_ints(f, "fmi2SetInteger", K_INTEGER, M_SET_INTS, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[])
{
    ENTER("fmi2SetBoolean");
    return set_ints(f, "fmi2SetBoolean", K_BOOLEAN, M_SET_BOOLS, vr, nvr, value);
}

/* fmi2GetString: the strings stay valid until the next fmi2GetString or fmi2FreeInstance */
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                fmi2String value[])
{
    PyObject *args[1], *list;
    size_t i;
    int gil, ok = 1;
    ENTER("fmi2GetString");
    if (null_arrays(f, "fmi2GetString", nvr, vr, value)) return fmi2Error;
    if (!check_refs(f, "fmi2GetString", vr, nvr, K_STRING, NULL, 0)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    gil = Py.GILState_Ensure();
    args[0] = view(vr, nvr, sizeof *vr, PYBUF_READ);
    list = call(f, "fmi2GetString", M_GET_STRINGS, args, 1);
    if (list != NULL && Py.List_Size(list) != (ptrdiff_t)nvr) ok = 0;
    for (i = 0; list != NULL && ok && i < nvr; i++)
        ok = (value[i] = Py.Unicode_AsUTF8(Py.List_GetItem(list, (ptrdiff_t)i))) != NULL;
    Py.Err_Clear();
    if (list != NULL && !ok)
        front_logf(f, fmi2Error, "fmi2GetString failed: the facade did not return %zu strings", nvr);
    if (f->strings) Py.DecRef(f->strings);
    f->strings = list;
    Py.GILState_Release(gil);
    return status_of(f, list != NULL && ok ? fmi2OK : fmi2Error);
}

/* fmi2SetString: each value must be valid UTF-8 (checked here, before the facade sees any) */
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                const fmi2String value[])
{
    PyObject *args[2], *list, *r = NULL;
    size_t i;
    int gil;
    ENTER("fmi2SetString");
    if (null_arrays(f, "fmi2SetString", nvr, vr, value)) return fmi2Error;
    if (!check_refs(f, "fmi2SetString", vr, nvr, K_STRING, value, 's')) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    for (i = 0; i < nvr; i++)
        if (value[i] == NULL) {
            front_logf(f, fmi2Error, "fmi2SetString refused: the value for %s is NULL; nothing was set",
                       f->names[vr[i]]);
            return fmi2Error;
        }
    gil = Py.GILState_Ensure();
    list = Py.List_New((ptrdiff_t)nvr);
    for (i = 0; list != NULL && i < nvr; i++) {
        PyObject *s = Py.Unicode_DecodeUTF8(value[i], (ptrdiff_t)strlen(value[i]), "strict");
        if (s == NULL) {
            Py.Err_Clear();
            front_logf(f, fmi2Error, "fmi2SetString refused: the value for %s is not valid UTF-8; "
                       "nothing was set", f->names[vr[i]]);
            Py.DecRef(list);
            Py.GILState_Release(gil);
            return fmi2Error;
        }
        Py.List_SetItem(list, (ptrdiff_t)i, s); /* steals s */
    }
    if (list != NULL) {
        args[0] = view(vr, nvr, sizeof *vr, PYBUF_READ);
        args[1] = list;
        r = call(f, "fmi2SetString", M_SET_STRINGS, args, 2);
        if (r) Py.DecRef(r);
    }
    Py.Err_Clear();
    Py.GILState_Release(gil);
    return status_of(f, r ? fmi2OK : fmi2Error);
}

/* An FMU state is the facade's state object (a Python object, held here) plus the front's
 * place in the call sequence when it was taken: a state set into an instance, a fresh one
 * included, brings the instance to that place (as the Reference FMUs do, whose state is the
 * whole ModelInstance). Serialised, the place is an 8-byte header before the facade's bytes. */
#define STATE_MAGIC 0x54534b53u /* "SKST" */
static const char STATE_HEADER[4] = {'T', 'K', 'S', '1'};

typedef struct {
    unsigned magic;
    PyObject *object; /* the facade's state */
    PyObject *bytes;  /* its serialisation, once asked for */
    State state;
} FrontState;

static FrontState *front_state(Front *f, const char *fn, fmi2FMUstate state)
{
    FrontState *s = (FrontState *)state;
    if (s == NULL || s->magic != STATE_MAGIC) {
        front_logf(f, fmi2Error, "%s refused: %p is not an FMU state of this FMU (NULL, freed, or "
                   "not made by fmi2GetFMUstate / fmi2DeSerializeFMUstate)", fn, state);
        return NULL;
    }
    return s;
}

/* Wrap a facade state object (a new reference, or NULL after an error) for the host. A call
 * that logged an error, or whose facade returned None (it refused, having logged why), gives
 * the host no state: the object is released here and *state is left as it was, because a host
 * frees no state after fmi2Error. GIL held. */
static fmi2Status wrap_state(Front *f, const char *fn, PyObject *object, State phase, fmi2FMUstate *state)
{
    FrontState *s;
    if (object == NULL) return fmi2Error;
    if (object == g_none || f->worst >= fmi2Error) {
        if (object == g_none && f->worst < fmi2Error)
            front_logf(f, fmi2Error, "%s failed: the facade gave no state", fn);
        Py.DecRef(object);
        return fmi2Error;
    }
    if ((s = (FrontState *)malloc(sizeof *s)) == NULL) {
        Py.DecRef(object);
        front_logf(f, fmi2Error, "%s failed: out of memory", fn);
        return fmi2Error;
    }
    s->magic = STATE_MAGIC;
    s->object = object;
    s->bytes = NULL;
    s->state = phase;
    *state = (fmi2FMUstate)s;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    PyObject *object;
    fmi2Status s;
    int gil;
    ENTER("fmi2GetFMUstate");
    if (null_arrays(f, "fmi2GetFMUstate", 1, state, state)) return fmi2Error;
    gil = Py.GILState_Ensure();
    object = call(f, "fmi2GetFMUstate", M_GET_STATE, NULL, 0);
    s = wrap_state(f, "fmi2GetFMUstate", object, f->state, state);
    Py.GILState_Release(gil);
    return status_of(f, s);
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FrontState *s;
    PyObject *args[1], *r;
    int gil;
    ENTER("fmi2SetFMUstate");
    if ((s = front_state(f, "fmi2SetFMUstate", state)) == NULL) return fmi2Error;
    gil = Py.GILState_Ensure();
    Py.IncRef(s->object);
    args[0] = s->object;
    r = call(f, "fmi2SetFMUstate", M_SET_STATE, args, 1);
    if (r) Py.DecRef(r);
    Py.GILState_Release(gil);
    if (r != NULL && f->worst < fmi2Error) f->state = s->state;
    return status_of(f, r ? fmi2OK : fmi2Error);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FrontState *s;
    int gil;
    ENTER("fmi2FreeFMUstate");
    if (state == NULL || *state == NULL) return fmi2OK; /* nothing to free */
    if ((s = front_state(f, "fmi2FreeFMUstate", *state)) == NULL) return fmi2Error;
    gil = Py.GILState_Ensure();
    Py.DecRef(s->object);
    if (s->bytes) Py.DecRef(s->bytes);
    Py.GILState_Release(gil);
    s->magic = 0;
    free(s);
    *state = NULL;
    return fmi2OK;
}

/* The state's bytes (made once by the facade's _fmu_state_to_bytes); GIL held */
static PyObject *state_bytes(Front *f, const char *fn, FrontState *s)
{
    if (s->bytes == NULL) {
        PyObject *args[1];
        Py.IncRef(s->object);
        args[0] = s->object;
        s->bytes = call(f, fn, M_TO_BYTES, args, 1);
    }
    return s->bytes;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    FrontState *s;
    PyObject *b;
    char *p;
    ptrdiff_t n = -1;
    int gil;
    ENTER("fmi2SerializedFMUstateSize");
    if (size == NULL) {
        front_logf(f, fmi2Error, "fmi2SerializedFMUstateSize refused: NULL size");
        return fmi2Error;
    }
    if ((s = front_state(f, "fmi2SerializedFMUstateSize", state)) == NULL) return fmi2Error;
    gil = Py.GILState_Ensure();
    b = state_bytes(f, "fmi2SerializedFMUstateSize", s);
    if (b != NULL && Py.Bytes_AsStringAndSize(b, &p, &n) != 0) n = -1;
    Py.Err_Clear();
    Py.GILState_Release(gil);
    if (n < 0) return fmi2Error;
    *size = 8 + (size_t)n;
    return status_of(f, fmi2OK);
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                        size_t size)
{
    FrontState *s;
    PyObject *b;
    char *p = NULL;
    ptrdiff_t n = -1;
    int gil;
    ENTER("fmi2SerializeFMUstate");
    if ((s = front_state(f, "fmi2SerializeFMUstate", state)) == NULL) return fmi2Error;
    gil = Py.GILState_Ensure();
    b = state_bytes(f, "fmi2SerializeFMUstate", s);
    if (b != NULL && Py.Bytes_AsStringAndSize(b, &p, &n) != 0) n = -1;
    Py.Err_Clear();
    if (n >= 0 && bytes != NULL && size >= 8 + (size_t)n) {
        memcpy(bytes, STATE_HEADER, 4);
        bytes[4] = (fmi2Byte)s->state;
        bytes[5] = bytes[6] = bytes[7] = 0;
        memcpy(bytes + 8, p, (size_t)n);
    }
    Py.GILState_Release(gil);
    if (n < 0) return fmi2Error;
    if (bytes == NULL || size < 8 + (size_t)n) {
        front_logf(f, fmi2Error, "fmi2SerializeFMUstate refused: a buffer of %zu bytes (NULL or "
                   "smaller than the %zu of fmi2SerializedFMUstateSize)", size, 8 + (size_t)n);
        return fmi2Error;
    }
    return status_of(f, fmi2OK);
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state)
{
    PyObject *args[1], *object;
    fmi2Status s;
    int gil;
    ENTER("fmi2DeSerializeFMUstate");
    if (state == NULL || (size > 0 && bytes == NULL)) {
        front_logf(f, fmi2Error, "fmi2DeSerializeFMUstate refused: NULL state or buffer");
        return fmi2Error;
    }
    if (size < 8 || memcmp(bytes, STATE_HEADER, 4) != 0 || (unsigned char)bytes[4] > S_TERMINATED ||
        bytes[5] != 0 || bytes[6] != 0 || bytes[7] != 0) {
        front_logf(f, fmi2Error, "fmi2DeSerializeFMUstate refused: %zu bytes that are not a "
                   "serialised state of this FMU (no TKS1 header with a known phase)", size);
        return fmi2Error;
    }
    /* the rest is parsed and checked against this FMU's layout by the facade, here: bytes
     * that do not fit are refused now, not at fmi2SetFMUstate */
    gil = Py.GILState_Ensure();
    args[0] = Py.Bytes_FromStringAndSize(bytes + 8, (ptrdiff_t)(size - 8));
    object = call(f, "fmi2DeSerializeFMUstate", M_FROM_BYTES, args, 1);
    s = wrap_state(f, "fmi2DeSerializeFMUstate", object, (State)(unsigned char)bytes[4], state);
    Py.GILState_Release(gil);
    return status_of(f, s);
}

/* fmi2DoStep: the facade's do_step(t, h); False (refused) is fmi2Discard, or fmi2Error when
 * the facade logged why (it always does) */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                             fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    double d[2];
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER("fmi2DoStep");
    if (f->state != S_STEP_COMPLETE &&
        sequence_error(f, "fmi2DoStep", f->state == S_TERMINATED ? "the instance was terminated"
                                                                 : "call fmi2ExitInitializationMode first"))
        return fmi2Error;
    d[0] = currentCommunicationPoint, d[1] = communicationStepSize;
    return simple_call(f, "fmi2DoStep", M_DO_STEP, d, NULL, 2, 1);
}

/* What the FMUs do not provide (capability flags false): refused with a message */
static fmi2Status not_provided(fmi2Component c, const char *fn, const char *why)
{
    ENTER(fn);
    front_logf(f, fmi2Error, "%s refused: %s", fn, why);
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                               size_t nUnknown, const fmi2ValueReference vKnown[],
                                               size_t nKnown, const fmi2Real dvKnown[],
                                               fmi2Real dvUnknown[])
{
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return not_provided(c, "fmi2GetDirectionalDerivative", "the FMU provides no directional "
                        "derivatives (providesDirectionalDerivative = false)");
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t nvr, const fmi2Integer order[],
                                              const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return not_provided(c, "fmi2SetRealInputDerivatives", "the FMU holds its inputs constant over "
                        "a step (canInterpolateInputs = false)");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t nvr, const fmi2Integer order[],
                                               fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return not_provided(c, "fmi2GetRealOutputDerivatives", "the FMU provides no output "
                        "derivatives (maxOutputDerivativeOrder = 0)");
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    return not_provided(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending "
                        "(canRunAsynchronuously = false)");
}

/* The status queries: only meaningful after fmi2Pending, which these FMUs never return */
#define STATUS_QUERY(FN, TYPE)                                                                 \
    EXPORT fmi2Status FN(fmi2Component c, const fmi2StatusKind s, TYPE *value)                 \
    {                                                                                          \
        ENTER(#FN);                                                                            \
        (void)s;                                                                               \
        if (null_arrays(f, #FN, 1, value, value)) return fmi2Error;                           \
        front_logf(f, fmi2OK, #FN ": no status to report (fmi2DoStep never returns fmi2Pending)"); \
        return fmi2Discard;                                                                    \
    }

STATUS_QUERY(fmi2GetStatus, fmi2Status)
STATUS_QUERY(fmi2GetRealStatus, fmi2Real)
STATUS_QUERY(fmi2GetIntegerStatus, fmi2Integer)
STATUS_QUERY(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_QUERY(fmi2GetStringStatus, fmi2String)
