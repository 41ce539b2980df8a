/* The walk over a chunk's records, in C: the replay's one per-message loop that is not
 * publishing. It does exactly what silog.replay.chunk_records.parse_message_records_in_python
 * does in Python (that function is the reference, and the fallback where this module was not
 * built); the tests run both over the same logs and damaged chunks.
 *
 * parse_message_records(records, position, end, number, order, lo, hi, channels, pending, cls)
 * appends cls(log_time, number, order + k, schema, channel, data, publish_time, sequence) to
 * pending for each message record k (counting every record from 1) whose channel id is in
 * channels (id -> (schema, channel)) and whose log time is in lo..hi; returns whether those
 * messages are in log-time order, and raises ValueError with what is wrong for a damaged
 * chunk. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

/* As silog.logs.records defines them: RECORD_HEAD, MESSAGE_FIELDS and MESSAGE. */
#define RECORD_HEAD 9         /* opcode u8, length u64 */
#define MESSAGE_FIELDS 22     /* channel id u16, sequence u32, log time u64, publish time u64 */
#define MESSAGE_OPCODE 0x05

static uint64_t read_u64(const unsigned char *at) {
    uint64_t value;
    memcpy(&value, at, 8);
    return value; /* MCAP is little-endian, and so is every machine this is built for */
}

static uint32_t read_u32(const unsigned char *at) {
    uint32_t value;
    memcpy(&value, at, 4);
    return value;
}

static uint16_t read_u16(const unsigned char *at) {
    uint16_t value;
    memcpy(&value, at, 2);
    return value;
}

/* The record's place in the log: order + count, as a Python int however large the offset. */
static PyObject *place(PyObject *order, uint64_t fast_order, int order_fits, uint64_t count) {
    if (order_fits) {
        return PyLong_FromUnsignedLongLong(fast_order + count);
    }
    PyObject *step = PyLong_FromUnsignedLongLong(count);
    if (step == NULL) {
        return NULL;
    }
    PyObject *sum = PyNumber_Add(order, step);
    Py_DECREF(step);
    return sum;
}

static PyObject *overrun_error(Py_ssize_t position, uint64_t length, Py_ssize_t end) {
    /* position + 9 + length - end, in Python ints: length may be anything up to 2**64 - 1. */
    PyObject *past = PyLong_FromUnsignedLongLong(length);
    PyObject *offset = PyLong_FromSsize_t(position + RECORD_HEAD - end);
    PyObject *total = (past && offset) ? PyNumber_Add(past, offset) : NULL;
    if (total != NULL) {
        PyErr_Format(PyExc_ValueError, "has a record running %S bytes past its end", total);
    }
    Py_XDECREF(past);
    Py_XDECREF(offset);
    Py_XDECREF(total);
    return NULL;
}

static PyObject *parse_message_records(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 10) {
        PyErr_Format(PyExc_TypeError, "parse_message_records takes 10 arguments (%zd given)",
                     nargs);
        return NULL;
    }
    PyObject *records = args[0];
    Py_ssize_t position = PyLong_AsSsize_t(args[1]);
    Py_ssize_t end = PyLong_AsSsize_t(args[2]);
    PyObject *number = args[3];
    PyObject *order = args[4];
    long long lo = PyLong_AsLongLong(args[5]);
    unsigned long long hi = PyLong_AsUnsignedLongLong(args[6]);
    PyObject *channels = args[7];
    PyObject *pending = args[8];
    PyObject *cls = args[9];
    if (PyErr_Occurred()) {
        return NULL;
    }
    if (!PyDict_Check(channels) || !PyList_Check(pending) || !PyType_Check(cls) ||
        !PyType_IsSubtype((PyTypeObject *)cls, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError,
                        "channels must be a dict, pending a list and cls a tuple type");
        return NULL;
    }
    PyTypeObject *type = (PyTypeObject *)cls;
    uint64_t fast_order = PyLong_AsUnsignedLongLong(order);
    int order_fits = !(fast_order == (uint64_t)-1 && PyErr_Occurred()) &&
                     fast_order < ((uint64_t)1 << 63);
    PyErr_Clear();

    Py_buffer view;
    if (PyObject_GetBuffer(records, &view, PyBUF_SIMPLE) < 0) {
        return NULL;
    }
    const unsigned char *buffer = view.buf;
    Py_ssize_t size = view.len;
    if (position < 0 || end > size || position > end) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "position and end must lie inside the buffer");
        return NULL;
    }

    uint64_t count = 0;
    uint64_t last_time = 0;
    int in_order = 1;
    /* The last channel id looked up, and what it maps to (borrowed from channels, which
     * nothing changes meanwhile; NULL for a channel left out): runs of one channel are common. */
    int looked_up = 0;
    uint16_t last_channel = 0;
    PyObject *last_found = NULL;
    while (position < end) {
        if (size - position < RECORD_HEAD) {
            PyErr_SetString(PyExc_ValueError, "ends inside a record header");
            goto fail;
        }
        const unsigned char *head = buffer + position;
        unsigned char opcode = head[0];
        uint64_t length = read_u64(head + 1);
        if (end - position < RECORD_HEAD || length > (uint64_t)(end - position - RECORD_HEAD)) {
            overrun_error(position, length, end);
            goto fail;
        }
        position += RECORD_HEAD + (Py_ssize_t)length;
        count += 1;
        if (opcode != MESSAGE_OPCODE) {
            continue;
        }
        if (length < MESSAGE_FIELDS) {
            PyErr_Format(PyExc_ValueError,
                         "has a message record of %llu bytes, shorter than a message's fields",
                         (unsigned long long)length);
            goto fail;
        }
        const unsigned char *fields = head + RECORD_HEAD;
        uint16_t channel_id = read_u16(fields);
        uint64_t log_time = read_u64(fields + 6);
        PyObject *found;
        if (looked_up && channel_id == last_channel) {
            found = last_found;
        } else {
            PyObject *key = PyLong_FromUnsignedLong(channel_id);
            if (key == NULL) {
                goto fail;
            }
            found = PyDict_GetItemWithError(channels, key);
            Py_DECREF(key);
            if (found == NULL && PyErr_Occurred()) {
                goto fail;
            }
            if (found != NULL && (!PyTuple_Check(found) || PyTuple_GET_SIZE(found) != 2)) {
                PyErr_SetString(PyExc_TypeError, "channels must map ids to (schema, channel)");
                goto fail;
            }
            looked_up = 1;
            last_channel = channel_id;
            last_found = found;
        }
        if (found == NULL || (lo >= 0 && log_time < (uint64_t)lo) || log_time > hi) {
            continue;
        }
        if (log_time < last_time) {
            in_order = 0;
        }
        last_time = log_time;
        PyObject *item = type->tp_alloc(type, 8);
        if (item == NULL) {
            goto fail;
        }
        /* Every slot is set before anything can look at the tuple; a failed slot stays NULL,
         * which deallocation skips. */
        PyObject *schema = PyTuple_GET_ITEM(found, 0);
        PyObject *channel = PyTuple_GET_ITEM(found, 1);
        Py_INCREF(number);
        Py_INCREF(schema);
        Py_INCREF(channel);
        PyTuple_SET_ITEM(item, 0, PyLong_FromUnsignedLongLong(log_time));
        PyTuple_SET_ITEM(item, 1, number);
        PyTuple_SET_ITEM(item, 2, place(order, fast_order, order_fits, count));
        PyTuple_SET_ITEM(item, 3, schema);
        PyTuple_SET_ITEM(item, 4, channel);
        PyTuple_SET_ITEM(item, 5,
                         PyBytes_FromStringAndSize((const char *)fields + MESSAGE_FIELDS,
                                                   (Py_ssize_t)(length - MESSAGE_FIELDS)));
        PyTuple_SET_ITEM(item, 6, PyLong_FromUnsignedLongLong(read_u64(fields + 14)));
        PyTuple_SET_ITEM(item, 7, PyLong_FromUnsignedLong(read_u32(fields + 2)));
        if (PyTuple_GET_ITEM(item, 0) == NULL || PyTuple_GET_ITEM(item, 2) == NULL ||
            PyTuple_GET_ITEM(item, 5) == NULL || PyTuple_GET_ITEM(item, 6) == NULL ||
            PyTuple_GET_ITEM(item, 7) == NULL) {
            Py_DECREF(item);
            goto fail;
        }
        int appended = PyList_Append(pending, item);
        Py_DECREF(item);
        if (appended < 0) {
            goto fail;
        }
    }
    PyBuffer_Release(&view);
    return PyBool_FromLong(in_order);

fail:
    PyBuffer_Release(&view);
    return NULL;
}

static PyMethodDef methods[] = {
    {"parse_message_records", (PyCFunction)(void (*)(void))parse_message_records, METH_FASTCALL,
     "Append a chunk's selected message records to a list, as tuples of the given type."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_chunk_records",
    .m_doc = "The replay's walk over a chunk's records, in C.",
    .m_size = -1,
    .m_methods = methods,
};

PyMODINIT_FUNC PyInit__chunk_records(void) { return PyModule_Create(&module_def); }
