/* The per-sample fast path of rotorfusion.RotorFilter.update.
 *
 * Calling a numba function from Python costs ~80 ns plus ~45 ns per array argument, and
 * indexing a row of the output block ~150 ns more: together more than the filter step
 * itself. This module does only the call: it checks the three sample vectors (exact float64
 * ndarrays of 3 contiguous entries), passes their data pointers to the filter step compiled
 * by numba as a C callback (filters.kernel.update_raw, the same step as the batch loop's), and
 * returns the next of the row views that Python prepared (asking Python for a new block of
 * rows when all are handed out). Anything else (lists, float32, strided views, a dt
 * argument, another time step, a wrong length) goes to the Python fallback, which does the
 * conversions, the checks, the time step's weights and the error messages, and then calls
 * step() here. There is no filter arithmetic here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

typedef long long (*step_fn)(double *, double *, double *, double *, long long);

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    step_fn fn;
    PyObject *buf;      /* the filter's buffer: float64, C-contiguous, writeable */
    PyObject *rows;     /* list of the row views of buf's output block */
    PyObject *fallback; /* callable (gyr, acc, mag, dt) -> quaternion */
    PyObject *renew;    /* callable () that gives the filter a new block (and calls bind) */
    double *bufp;
    Py_ssize_t b_dt;    /* index of the time step in buf */
    Py_ssize_t b_nomag; /* index of the three zeros read for a 6-axis sample */
    double dt;          /* the rate's time step: the fast path runs while buf[b_dt] == dt */
    long long full;     /* the step's answer when every row has been handed out */
    Py_ssize_t size;    /* entries of buf, all of which the step may read or write */
} Updater;

/* A float64 vector of 3 aligned, contiguous, native-order entries. */
static inline int
is_sample(PyObject *o)
{
    if (!PyArray_CheckExact(o)) {
        return 0;
    }
    PyArrayObject *a = (PyArrayObject *)o;
    return PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) == 3 && PyArray_TYPE(a) == NPY_DOUBLE &&
           PyArray_ISCARRAY_RO(a) && PyArray_ISNOTSWAPPED(a);
}

/* The step on three checked vectors (mag may be Py_None): the row view, or NULL. */
static PyObject *
do_step(Updater *self, PyObject *gyr, PyObject *acc, PyObject *mag)
{
    double *g = (double *)PyArray_DATA((PyArrayObject *)gyr);
    double *a = (double *)PyArray_DATA((PyArrayObject *)acc);
    long long has_mag = mag != Py_None;
    double *m = has_mag ? (double *)PyArray_DATA((PyArrayObject *)mag)
                        : self->bufp + self->b_nomag;
    long long row = self->fn(self->bufp, g, a, m, has_mag);
    if (row == self->full) {
        /* every row handed out (the kernel changed nothing): a new block, then again */
        PyObject *res = PyObject_CallNoArgs(self->renew);
        if (res == NULL) {
            return NULL;
        }
        Py_DECREF(res);
        if (!has_mag) {
            m = self->bufp + self->b_nomag;
        }
        row = self->fn(self->bufp, g, a, m, has_mag);
    }
    if (row >= 0 && row < PyList_GET_SIZE(self->rows)) {
        PyObject *q = PyList_GET_ITEM(self->rows, row);
        Py_INCREF(q);
        return q;
    }
    PyErr_Format(PyExc_RuntimeError, "the filter step returned %lld", row);
    return NULL;
}

static PyObject *
updater_vectorcall(PyObject *self_obj, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    Updater *self = (Updater *)self_obj;
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    if (kwnames == NULL && nargs == 4 && args[3] == Py_None && self->bufp[self->b_dt] == self->dt &&
        is_sample(args[0]) && is_sample(args[1]) && (args[2] == Py_None || is_sample(args[2]))) {
        return do_step(self, args[0], args[1], args[2]);
    }
    return PyObject_Vectorcall(self->fallback, args, nargsf, kwnames);
}

static PyObject *
updater_step(PyObject *self_obj, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(gyr, acc, mag) takes 3 arguments");
        return NULL;
    }
    if (!is_sample(args[0]) || !is_sample(args[1]) || !(args[2] == Py_None || is_sample(args[2]))) {
        PyErr_SetString(PyExc_TypeError, "step needs float64 vectors of 3 contiguous entries");
        return NULL;
    }
    return do_step((Updater *)self_obj, args[0], args[1], args[2]);
}

static int
set_buffer(Updater *self, PyObject *buf, PyObject *rows)
{
    if (!PyArray_CheckExact(buf) || PyArray_TYPE((PyArrayObject *)buf) != NPY_DOUBLE ||
        !PyArray_ISCARRAY((PyArrayObject *)buf) || PyArray_NDIM((PyArrayObject *)buf) != 1 ||
        PyArray_ISBYTESWAPPED((PyArrayObject *)buf)) {
        PyErr_SetString(PyExc_TypeError, "buf must be a writeable, C-contiguous float64 vector");
        return -1;
    }
    if (!PyList_CheckExact(rows)) {
        PyErr_SetString(PyExc_TypeError, "rows must be a list");
        return -1;
    }
    if (PyArray_DIM((PyArrayObject *)buf, 0) != self->size) {
        PyErr_SetString(PyExc_ValueError, "buf does not have the size the step reads and writes");
        return -1;
    }
    Py_INCREF(buf);
    Py_INCREF(rows);
    Py_XSETREF(self->buf, buf);
    Py_XSETREF(self->rows, rows);
    self->bufp = (double *)PyArray_DATA((PyArrayObject *)buf);
    return 0;
}

static int
updater_init(PyObject *self_obj, PyObject *args, PyObject *kwds)
{
    Updater *self = (Updater *)self_obj;
    static char *kwlist[] = {"address", "buf", "rows", "fallback", "renew", "b_dt", "b_nomag",
                             "dt", "full", "size", NULL};
    unsigned long long address;
    PyObject *buf, *rows, *fallback, *renew;
    Py_ssize_t b_dt, b_nomag, size;
    double dt;
    long long full;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "KOOOOnndLn", kwlist, &address, &buf, &rows,
                                     &fallback, &renew, &b_dt, &b_nomag, &dt, &full, &size)) {
        return -1;
    }
    if (address == 0 || !PyCallable_Check(fallback) || !PyCallable_Check(renew) || b_dt < 0 ||
        b_nomag < 0 || full >= 0 || size <= b_dt || size < b_nomag + 3) {
        PyErr_SetString(PyExc_ValueError, "bad address, callable, index or code");
        return -1;
    }
    self->fn = (step_fn)(uintptr_t)address;
    self->b_dt = b_dt;
    self->b_nomag = b_nomag;
    self->dt = dt;
    self->full = full;
    self->size = size;
    if (set_buffer(self, buf, rows) < 0) {
        return -1;
    }
    Py_INCREF(fallback);
    Py_XSETREF(self->fallback, fallback);
    Py_INCREF(renew);
    Py_XSETREF(self->renew, renew);
    self->vectorcall = updater_vectorcall;
    return 0;
}

static PyObject *
updater_bind(PyObject *self_obj, PyObject *args)
{
    PyObject *buf, *rows;
    if (!PyArg_ParseTuple(args, "OO", &buf, &rows)) {
        return NULL;
    }
    if (set_buffer((Updater *)self_obj, buf, rows) < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static int
updater_traverse(PyObject *self_obj, visitproc visit, void *arg)
{
    Updater *self = (Updater *)self_obj;
    Py_VISIT(self->buf);
    Py_VISIT(self->rows);
    Py_VISIT(self->fallback);
    Py_VISIT(self->renew);
    return 0;
}

static int
updater_clear(PyObject *self_obj)
{
    Updater *self = (Updater *)self_obj;
    Py_CLEAR(self->buf);
    Py_CLEAR(self->rows);
    Py_CLEAR(self->fallback);
    Py_CLEAR(self->renew);
    self->bufp = NULL;
    self->vectorcall = NULL;
    return 0;
}

static void
updater_dealloc(PyObject *self_obj)
{
    PyObject_GC_UnTrack(self_obj);
    updater_clear(self_obj);
    Py_TYPE(self_obj)->tp_free(self_obj);
}

static PyObject *
updater_call(PyObject *self_obj, PyObject *args, PyObject *kwargs)
{
    Updater *self = (Updater *)self_obj;
    if (self->fallback == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Updater is not initialised");
        return NULL;
    }
    if (self->vectorcall != NULL && kwargs == NULL) {
        return updater_vectorcall(self_obj, &PyTuple_GET_ITEM(args, 0), PyTuple_GET_SIZE(args),
                                  NULL);
    }
    return PyObject_Call(self->fallback, args, kwargs);
}

static PyMethodDef updater_methods[] = {
    {"bind", updater_bind, METH_VARARGS,
     "bind(buf, rows): use another buffer and its list of row views."},
    {"step", (PyCFunction)(void (*)(void))updater_step, METH_FASTCALL,
     "step(gyr, acc, mag): the step on checked float64 (3,) vectors (mag may be None) with the "
     "buffer's current time step; the row view."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject UpdaterType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rotorfusion._fastupdate.Updater",
    .tp_doc = "Updater(address, buf, rows, fallback, renew, b_dt, b_nomag, dt, full, size): the "
              "fast path of RotorFilter.update; call it as (gyr, acc, mag, dt).",
    .tp_basicsize = sizeof(Updater),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_new = PyType_GenericNew,
    .tp_init = updater_init,
    .tp_dealloc = updater_dealloc,
    .tp_traverse = updater_traverse,
    .tp_clear = updater_clear,
    .tp_call = updater_call,
    .tp_vectorcall_offset = offsetof(Updater, vectorcall),
    .tp_methods = updater_methods,
};

static struct PyModuleDef fastupdate_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "rotorfusion._fastupdate",
    .m_doc = "The C call of RotorFilter.update's fast path (no filter arithmetic here).",
    .m_size = -1,
};

PyMODINIT_FUNC
PyInit__fastupdate(void)
{
    import_array();
    if (PyType_Ready(&UpdaterType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&fastupdate_module);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&UpdaterType);
    if (PyModule_AddObject(m, "Updater", (PyObject *)&UpdaterType) < 0) {
        Py_DECREF(&UpdaterType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
