/* rotorfusion._engine: the generated C filter step (csrc/rotorfusion.c) as the engine of the
 * Python package, in float64 and float32 builds (_engine64.c, _engine32.c).
 *
 * run() is kernel.run (the batch loop over one recording) with the GIL released, so that
 * Python threads can filter a stack of sensors in parallel; step() is one sample (the tests'
 * entry); coefficients() and weights() expose rf_coefficients / rf_weights for the tests that
 * compare them with the Python derivation; update_raw_address() is the C callback of
 * rotorfusion._fastupdate (RotorFilter.update). Arguments are checked here (dtype, shape,
 * contiguity, writeability): a wrong one raises TypeError or ValueError, never a bad read. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#define RF_DOUBLE
#include "rotorfusion.h"
#undef RF_DOUBLE

void rf_run64(double *, const double *, ptrdiff_t, const double *, const double *,
              const double *, const double *, ptrdiff_t, const double *, ptrdiff_t, double *,
              uint8_t *, double *, double *);
void rf_run32(float *, const float *, ptrdiff_t, const float *, const float *, const float *,
              const float *, ptrdiff_t, const float *, ptrdiff_t, float *, uint8_t *, float *,
              float *);
int rf_step_raw64(double *, const double *, const double *, const double *, const double *,
                  double, double, double);
int rf_step_raw32(float *, const float *, const float *, const float *, const float *, float,
                  float, float);
void rf_coefficients_raw64(const rf_params *, int, int, double *);
void rf_coefficients_raw32(const rf_params *, int, int, float *);
void rf_weights_raw64(const rf_params *, double, double *, double *);
void rf_weights_raw32(const rf_params *, double, float *, float *);
long long rf_update_raw64(double *, double *, double *, double *, long long);
int rf_spec_raw64(const double *);
int rf_spec_raw32(const float *);

/* the builds for the presets' switches (_engine{64,32}_{default,paper,offline}.c, RF_SPEC) */
typedef void (*run64_fn)(double *, const double *, ptrdiff_t, const double *, const double *,
                         const double *, const double *, ptrdiff_t, const double *, ptrdiff_t,
                         double *, uint8_t *, double *, double *);
typedef void (*run32_fn)(float *, const float *, ptrdiff_t, const float *, const float *,
                         const float *, const float *, ptrdiff_t, const float *, ptrdiff_t,
                         float *, uint8_t *, float *, float *);
typedef long long (*update_fn)(double *, double *, double *, double *, long long);
#define SPECIALISED(name)                                                                       \
    void rf_run64_##name(double *, const double *, ptrdiff_t, const double *, const double *,   \
                         const double *, const double *, ptrdiff_t, const double *, ptrdiff_t,  \
                         double *, uint8_t *, double *, double *);                              \
    void rf_run32_##name(float *, const float *, ptrdiff_t, const float *, const float *,       \
                         const float *, const float *, ptrdiff_t, const float *, ptrdiff_t,     \
                         float *, uint8_t *, float *, float *);                                 \
    long long rf_update_raw64_##name(double *, double *, double *, double *, long long);
SPECIALISED(default)
#if RF_SPEC_PAPER != RF_SPEC_DEFAULT
SPECIALISED(paper)
#endif
#if RF_SPEC_OFFLINE != RF_SPEC_DEFAULT && RF_SPEC_OFFLINE != RF_SPEC_PAPER
SPECIALISED(offline)
#endif

static const struct {
    int spec;
    run64_fn run64;
    run32_fn run32;
    update_fn update;
} BUILDS[] = {
    {RF_SPEC_DEFAULT, rf_run64_default, rf_run32_default, rf_update_raw64_default},
#if RF_SPEC_PAPER != RF_SPEC_DEFAULT
    {RF_SPEC_PAPER, rf_run64_paper, rf_run32_paper, rf_update_raw64_paper},
#endif
#if RF_SPEC_OFFLINE != RF_SPEC_DEFAULT && RF_SPEC_OFFLINE != RF_SPEC_PAPER
    {RF_SPEC_OFFLINE, rf_run64_offline, rf_run32_offline, rf_update_raw64_offline},
#endif
};
#define NBUILDS ((int)(sizeof BUILDS / sizeof BUILDS[0]))

/* the index in BUILDS of the build for the switches spec, or -1 (the generic build) */
static int
build_of(int spec)
{
    for (int i = 0; i < NBUILDS; i++) {
        if (BUILDS[i].spec == spec) {
            return i;
        }
    }
    return -1;
}

/* obj as an aligned, C-contiguous, native ndarray of type typenum and ndim dimensions whose
 * shape is dims (-1: any); NULL with an exception otherwise. */
static PyArrayObject *
check(PyObject *obj, const char *name, int typenum, int ndim, const npy_intp *dims, int writeable)
{
    if (!PyArray_Check(obj)) {
        PyErr_Format(PyExc_TypeError, "%s must be a numpy array", name);
        return NULL;
    }
    PyArrayObject *a = (PyArrayObject *)obj;
    if (PyArray_TYPE(a) != typenum || !PyArray_ISCARRAY_RO(a) || PyArray_ISBYTESWAPPED(a) ||
        (writeable && !PyArray_ISWRITEABLE(a))) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s array of %s", name,
                     writeable ? " writeable" : "", typenum == NPY_DOUBLE ? "float64"
                     : typenum == NPY_FLOAT ? "float32" : "uint8");
        return NULL;
    }
    if (PyArray_NDIM(a) != ndim) {
        PyErr_Format(PyExc_ValueError, "%s must have %d dimensions, got %d", name, ndim,
                     PyArray_NDIM(a));
        return NULL;
    }
    for (int i = 0; i < ndim; i++) {
        if (dims[i] >= 0 && PyArray_DIM(a, i) != dims[i]) {
            PyErr_Format(PyExc_ValueError, "%s has the wrong shape (axis %d is %zd, expected %zd)",
                         name, i, (Py_ssize_t)PyArray_DIM(a, i), (Py_ssize_t)dims[i]);
            return NULL;
        }
    }
    return a;
}

#define DIMS(...) ((const npy_intp[]){__VA_ARGS__})

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

/* Fault in the pages of an output array before the loop writes it: one madvise
 * (MADV_POPULATE_WRITE, Linux 5.14+) instead of a page fault per 4 KiB page inside the loop
 * (fuse's outputs are fresh np.empty arrays, new memory from the kernel for large ones:
 * ~30-50 ns a sample of the loop's time on this machine's VM). Only the whole pages inside
 * the array, only for arrays of 16 pages or more, and not where its first and last pages are
 * resident already; nothing is written, and an error (an older kernel, a mapping that cannot
 * be populated) leaves the loop to fault them in as before. */
static void
prefault(void *data, size_t nbytes)
{
#if defined(__linux__) && defined(MADV_POPULATE_WRITE)
    static uintptr_t page;
    if (page == 0) {
        const long p = sysconf(_SC_PAGESIZE);
        page = p > 0 ? (uintptr_t)p : 4096;
    }
    const uintptr_t lo = ((uintptr_t)data + page - 1) & ~(page - 1);
    const uintptr_t hi = ((uintptr_t)data + nbytes) & ~(page - 1);
    unsigned char first = 0, last = 0;
    /* already there (memory reused from the heap: populating it again walks every page for
     * nothing, ~4 ns a sample): the first and the last page resident (mincore) */
    if (hi >= lo + 16 * page &&
        !(mincore((void *)lo, 1, &first) == 0 && (first & 1) &&
          mincore((void *)(hi - page), 1, &last) == 0 && (last & 1))) {
        (void)madvise((void *)lo, hi - lo, MADV_POPULATE_WRITE);
    }
#else
    (void)data;
    (void)nbytes;
#endif
}

static void
prefault_outputs(PyArrayObject *oq, PyArrayObject *of, PyArrayObject *ob, PyArrayObject *og,
                 int diag)
{
    prefault(PyArray_DATA(oq), (size_t)PyArray_NBYTES(oq));
    prefault(PyArray_DATA(of), (size_t)PyArray_NBYTES(of));
    if (diag) {
        prefault(PyArray_DATA(ob), (size_t)PyArray_NBYTES(ob));
        prefault(PyArray_DATA(og), (size_t)PyArray_NBYTES(og));
    }
}

static PyObject *
engine_run(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 11 && nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "run(gyr, acc, mag, dt, k, cf, st, out_q, out_flags, "
                        "out_bias, out_gate[, generic])");
        return NULL;
    }
    const int generic = nargs == 12 ? PyObject_IsTrue(args[11]) : 0;
    if (generic < 0) {
        return NULL;
    }
    if (!PyArray_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "gyr must be a numpy array");
        return NULL;
    }
    const int t = PyArray_TYPE((PyArrayObject *)args[0]);
    if (t != NPY_DOUBLE && t != NPY_FLOAT) {
        PyErr_SetString(PyExc_TypeError, "gyr must be float64 or float32");
        return NULL;
    }
    PyArrayObject *gyr = check(args[0], "gyr", t, 2, DIMS(-1, 3), 0);
    if (gyr == NULL) {
        return NULL;
    }
    const npy_intp n = PyArray_DIM(gyr, 0);
    PyArrayObject *acc = check(args[1], "acc", t, 2, DIMS(n, 3), 0);
    PyArrayObject *mag = acc ? check(args[2], "mag", t, 2, DIMS(-1, 3), 0) : NULL;
    PyArrayObject *dt = mag ? check(args[3], "dt", t, 1, DIMS(-1), 0) : NULL;
    PyArrayObject *k = dt ? check(args[4], "k", t, 2, DIMS(-1, 2), 0) : NULL;
    PyArrayObject *cf = k ? check(args[5], "cf", t, 1, DIMS(RF_NCOEF), 0) : NULL;
    PyArrayObject *st = cf ? check(args[6], "st", t, 1, DIMS(RF_NSTATE), 1) : NULL;
    PyArrayObject *oq = st ? check(args[7], "out_q", t, 2, DIMS(n, 4), 1) : NULL;
    PyArrayObject *of = oq ? check(args[8], "out_flags", NPY_UINT8, 1, DIMS(n), 1) : NULL;
    PyArrayObject *ob = of ? check(args[9], "out_bias", t, 2, DIMS(-1, 3), 1) : NULL;
    PyArrayObject *og = ob ? check(args[10], "out_gate", t, 2, DIMS(PyArray_DIM(ob, 0), 2), 1)
                           : NULL;
    if (og == NULL) {
        return NULL;
    }
    const npy_intp ndt = PyArray_DIM(dt, 0), nk = PyArray_DIM(k, 0);
    const int diag = PyArray_DIM(ob, 0) == n;
    double has_mag_d = t == NPY_DOUBLE ? ((double *)PyArray_DATA(cf))[RF_C_HAS_MAG]
                                       : (double)((float *)PyArray_DATA(cf))[RF_C_HAS_MAG];
    const npy_intp nm = PyArray_DIM(mag, 0);
    if ((ndt != 1 && ndt != n) || ndt == 0 || (nk != 1 && nk != n) || nk == 0 ||
        (diag == 0 && PyArray_DIM(ob, 0) != 0) || (has_mag_d != 0.0 && nm != n) ||
        (has_mag_d == 0.0 && nm == 0 && n > 0)) {
        PyErr_SetString(PyExc_ValueError, "dt, k need 1 or N rows, mag N rows (with a "
                        "magnetometer), out_bias/out_gate N or 0 rows");
        return NULL;
    }
    void *pm = PyArray_DATA(mag);
    const int b = generic ? -1 : build_of(t == NPY_DOUBLE ? rf_spec_raw64(PyArray_DATA(cf))
                                                          : rf_spec_raw32(PyArray_DATA(cf)));
    if (t == NPY_DOUBLE) {
        const run64_fn run = b < 0 ? rf_run64 : BUILDS[b].run64;
        Py_BEGIN_ALLOW_THREADS
        prefault_outputs(oq, of, ob, og, diag);
        run(PyArray_DATA(st), PyArray_DATA(cf), n, PyArray_DATA(gyr), PyArray_DATA(acc),
                 pm, PyArray_DATA(dt), ndt, PyArray_DATA(k), nk, PyArray_DATA(oq),
                 PyArray_DATA(of), diag ? PyArray_DATA(ob) : NULL, diag ? PyArray_DATA(og) : NULL);
        Py_END_ALLOW_THREADS
    } else {
        const run32_fn run = b < 0 ? rf_run32 : BUILDS[b].run32;
        Py_BEGIN_ALLOW_THREADS
        prefault_outputs(oq, of, ob, og, diag);
        run(PyArray_DATA(st), PyArray_DATA(cf), n, PyArray_DATA(gyr), PyArray_DATA(acc),
                 pm, PyArray_DATA(dt), ndt, PyArray_DATA(k), nk, PyArray_DATA(oq),
                 PyArray_DATA(of), diag ? PyArray_DATA(ob) : NULL, diag ? PyArray_DATA(og) : NULL);
        Py_END_ALLOW_THREADS
    }
    Py_RETURN_NONE;
}

static PyObject *
engine_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "step(st, cf, gyr, acc, mag, dt, k, kh)");
        return NULL;
    }
    if (!PyArray_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "st must be a numpy array");
        return NULL;
    }
    const int t = PyArray_TYPE((PyArrayObject *)args[0]);
    PyArrayObject *st = check(args[0], "st", t, 1, DIMS(RF_NSTATE), 1);
    PyArrayObject *cf = st ? check(args[1], "cf", t, 1, DIMS(RF_NCOEF), 0) : NULL;
    PyArrayObject *g = cf ? check(args[2], "gyr", t, 1, DIMS(3), 0) : NULL;
    PyArrayObject *a = g ? check(args[3], "acc", t, 1, DIMS(3), 0) : NULL;
    PyArrayObject *m = a ? check(args[4], "mag", t, 1, DIMS(3), 0) : NULL;
    if (m == NULL) {
        return NULL;
    }
    double dt = PyFloat_AsDouble(args[5]), k = PyFloat_AsDouble(args[6]),
           kh = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred()) {
        return NULL;
    }
    int flags;
    if (t == NPY_DOUBLE) {
        flags = rf_step_raw64(PyArray_DATA(st), PyArray_DATA(cf), PyArray_DATA(g),
                              PyArray_DATA(a), PyArray_DATA(m), dt, k, kh);
    } else if (t == NPY_FLOAT) {
        flags = rf_step_raw32(PyArray_DATA(st), PyArray_DATA(cf), PyArray_DATA(g),
                              PyArray_DATA(a), PyArray_DATA(m), (float)dt, (float)k, (float)kh);
    } else {
        PyErr_SetString(PyExc_TypeError, "st must be float64 or float32");
        return NULL;
    }
    return PyLong_FromLong(flags);
}

/* an rf_params from a tuple of the FilterParams fields in order (RF_PARAMS_FIELDS) */
static int
params_from_tuple(PyObject *tup, rf_params *p)
{
    if (!PyTuple_Check(tup)) {
        PyErr_SetString(PyExc_TypeError, "params must be a tuple of the rf_params fields");
        return -1;
    }
    Py_ssize_t i = 0, size = PyTuple_GET_SIZE(tup);
#define RF_FIELD(type, name)                                                                    \
    if (i >= size) {                                                                            \
        PyErr_SetString(PyExc_ValueError, "too few rf_params fields");                         \
        return -1;                                                                              \
    }                                                                                           \
    p->name = (type)PyFloat_AsDouble(PyTuple_GET_ITEM(tup, i));                                 \
    i++;
    RF_PARAMS_FIELDS(RF_FIELD)
#undef RF_FIELD
    if (i != size) {
        PyErr_SetString(PyExc_ValueError, "too many rf_params fields");
        return -1;
    }
    return PyErr_Occurred() ? -1 : 0;
}

static PyObject *
engine_coefficients(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *tup;
    int frame, has_mag, single;
    rf_params p;
    if (!PyArg_ParseTuple(args, "Oipp", &tup, &frame, &has_mag, &single) ||
        params_from_tuple(tup, &p) < 0) {
        return NULL;
    }
    npy_intp dim = RF_NCOEF;
    PyObject *out = PyArray_SimpleNew(1, &dim, single ? NPY_FLOAT : NPY_DOUBLE);
    if (out == NULL) {
        return NULL;
    }
    if (single) {
        rf_coefficients_raw32(&p, frame, has_mag, PyArray_DATA((PyArrayObject *)out));
    } else {
        rf_coefficients_raw64(&p, frame, has_mag, PyArray_DATA((PyArrayObject *)out));
    }
    return out;
}

static PyObject *
engine_weights(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *tup;
    double dt;
    rf_params p;
    if (!PyArg_ParseTuple(args, "Od", &tup, &dt) || params_from_tuple(tup, &p) < 0) {
        return NULL;
    }
    double k, kh;
    rf_weights_raw64(&p, dt, &k, &kh);
    return Py_BuildValue("dd", k, kh);
}

static PyObject *
engine_update_raw_address(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    long spec = -1;
    if (nargs > 1) {
        PyErr_SetString(PyExc_TypeError, "update_raw_address([spec])");
        return NULL;
    }
    if (nargs == 1) {
        spec = PyLong_AsLong(args[0]);
        if (spec == -1 && PyErr_Occurred()) {
            return NULL;
        }
    }
    const int b = spec < 0 ? -1 : build_of((int)spec);
    return PyLong_FromVoidPtr((void *)(b < 0 ? rf_update_raw64 : BUILDS[b].update));
}

static PyObject *
engine_spec(PyObject *self, PyObject *arg)
{
    (void)self;
    PyArrayObject *cf = (PyArrayObject *)arg;
    if (!PyArray_Check(arg) || PyArray_NDIM(cf) != 1 || PyArray_DIM(cf, 0) != RF_NCOEF ||
        !PyArray_ISCARRAY_RO(cf) || PyArray_ISBYTESWAPPED(cf) ||
        (PyArray_TYPE(cf) != NPY_DOUBLE && PyArray_TYPE(cf) != NPY_FLOAT)) {
        PyErr_SetString(PyExc_TypeError, "cf must be a C-contiguous float64 or float32 array "
                        "of NCOEF entries");
        return NULL;
    }
    const int spec = PyArray_TYPE(cf) == NPY_DOUBLE ? rf_spec_raw64(PyArray_DATA(cf))
                                                    : rf_spec_raw32(PyArray_DATA(cf));
    return Py_BuildValue("(ii)", spec, build_of(spec) >= 0);
}

static PyMethodDef methods[] = {
    {"run", (PyCFunction)(void (*)(void))engine_run, METH_FASTCALL,
     "run(gyr, acc, mag, dt, k, cf, st, out_q, out_flags, out_bias, out_gate[, generic]): "
     "kernel.run in C (the build for cf's switches when there is one, unless generic)"},
    {"step", (PyCFunction)(void (*)(void))engine_step, METH_FASTCALL,
     "step(st, cf, gyr, acc, mag, dt, k, kh) -> flags: kernel.step in C"},
    {"coefficients", engine_coefficients, METH_VARARGS,
     "coefficients(fields, frame, has_mag, single) -> cf: rf_coefficients"},
    {"weights", engine_weights, METH_VARARGS, "weights(fields, dt) -> (k, kh): rf_weights"},
    {"update_raw_address", (PyCFunction)(void (*)(void))engine_update_raw_address, METH_FASTCALL,
     "update_raw_address([spec]): address of the C step on RotorFilter's buffer "
     "(kernel.update_raw's signature), the build for the switches spec when there is one"},
    {"spec", engine_spec, METH_O,
     "spec(cf) -> (rf_spec(cf), whether a build for those switches exists)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "rotorfusion._engine",
                                    "The generated C filter step (csrc/) as the package's engine.",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC
PyInit__engine(void)
{
    import_array();
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    PyObject *specs = PyTuple_New(NBUILDS);
    if (specs == NULL) {
        Py_DECREF(m);
        return NULL;
    }
    for (int i = 0; i < NBUILDS; i++) {
        PyTuple_SET_ITEM(specs, i, PyLong_FromLong(BUILDS[i].spec));
    }
    if (PyModule_AddIntConstant(m, "NSTATE", RF_NSTATE) < 0 ||
        PyModule_AddIntConstant(m, "NCOEF", RF_NCOEF) < 0 ||
        PyModule_AddObject(m, "SPECS", specs) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
