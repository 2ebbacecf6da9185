/* The C kernels of cloud_filter's chain (core/voxels.py, core/clusters.py and core/unstack.py
 * wrap and document them; core/target.py runs the chain).
 *
 * Why C: in numpy the chain's largest costs were sorts: of the voxel keys of ~100,000 points
 * (voxel grid), and of every edge of the radius graph (the nearest neighbours of the outlier
 * filter, the connected components), on top of scipy's kd-tree pair query (~4 ms of ~18 ms on a
 * VGA frame). Hash tables need no sort: the voxel sums accumulate per key, and since the points of
 * the radius graph are voxel centroids, at most one per voxel, a hash grid of cells one radius
 * wide holds a handful of points per cell: every pair is found by scanning each cell against
 * itself and its 13 forward neighbours, once.
 *
 * Only Python's C API and its buffer protocol: no numpy headers, nothing to configure at build.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* cell coordinates are packed in 21 bits each, offset by one so a neighbour at -1 stays >= 0 */
#define AXIS_BITS 21
#define AXIS_CELLS ((int64_t)1 << AXIS_BITS)

typedef struct {
    int32_t *first, *second;
    float *distance;
    Py_ssize_t size, capacity;
} Pairs;

/* Room for ``more`` pairs: candidates are written unconditionally and kept by advancing size,
 * which costs less than a mispredicted branch per candidate. */
static int pairs_reserve(Pairs *p, Py_ssize_t more) {
    if (p->size + more <= p->capacity) return 0;
    Py_ssize_t cap = p->capacity ? 2 * p->capacity : 4096;
    while (cap < p->size + more) cap *= 2;
    int32_t *f = realloc(p->first, cap * sizeof(int32_t));
    if (f) p->first = f;
    int32_t *s = realloc(p->second, cap * sizeof(int32_t));
    if (s) p->second = s;
    float *x = realloc(p->distance, cap * sizeof(float));
    if (x) p->distance = x;
    if (!f || !s || !x) return -1;
    p->capacity = cap;
    return 0;
}

/* PyArg_ParseTuple's O& converters: a C-contiguous buffer of one element type (kind and size),
 * so an array of another dtype is refused instead of read as this one (its shape is not checked:
 * each kernel checks its lengths). Released again when a later argument fails
 * (Py_CLEANUP_SUPPORTED). */
static int typed_buffer(PyObject *obj, Py_buffer *buf, char kind, Py_ssize_t size, const char *name) {
    if (obj == NULL) {
        PyBuffer_Release(buf);
        return 1;
    }
    if (PyObject_GetBuffer(obj, buf, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return 0;
    const char *format = buf->format ? buf->format : "B", *f = format;
    if (*f == '@' || *f == '=' || *f == (PY_LITTLE_ENDIAN ? '<' : '>')) f++; /* native order */
    char got = f[0] && !f[1] ? (strchr("bhilqn", f[0]) ? 'i' : strchr("efd", f[0]) ? 'f' : f[0]) : 0;
    if (got != kind || buf->itemsize != size) {
        PyErr_Format(PyExc_TypeError, "expected a contiguous buffer of %s, got format '%s'", name, format);
        PyBuffer_Release(buf);
        return 0;
    }
    return Py_CLEANUP_SUPPORTED;
}

static int as_int32(PyObject *o, void *b) { return typed_buffer(o, b, 'i', 4, "int32"); }
static int as_int64(PyObject *o, void *b) { return typed_buffer(o, b, 'i', 8, "int64"); }
static int as_float32(PyObject *o, void *b) { return typed_buffer(o, b, 'f', 4, "float32"); }
static int as_float64(PyObject *o, void *b) { return typed_buffer(o, b, 'f', 8, "float64"); }
static int as_bool(PyObject *o, void *b) { return typed_buffer(o, b, '?', 1, "bool"); }

static uint64_t slot_of(int64_t key, int bits) {
    return ((uint64_t)key * 0x9E3779B97F4A7C15ull) >> (64 - bits);
}

/* A hash table from int64 keys to int32 values (-1: an empty slot), open addressing with linear
 * probing, sized at least twice its entries so probing ends. */
typedef struct {
    int64_t *key;
    int32_t *value;
    int bits;
    Py_ssize_t slots;
} Table;

static int table_init(Table *t, Py_ssize_t entries) { /* 0, or -1 out of memory */
    t->bits = 4;
    while (((Py_ssize_t)1 << t->bits) < 2 * entries) t->bits++;
    t->slots = (Py_ssize_t)1 << t->bits;
    t->key = malloc(t->slots * sizeof(int64_t));
    t->value = malloc(t->slots * sizeof(int32_t));
    if (!t->key || !t->value) return -1;
    memset(t->value, 0xff, t->slots * sizeof(int32_t));
    return 0;
}

static void table_free(Table *t) {
    free(t->key);
    free(t->value);
}

/* The slot holding ``key``, or the empty one where it goes. */
static uint64_t probe(const Table *t, int64_t key) {
    uint64_t mask = ((uint64_t)1 << t->bits) - 1, s = slot_of(key, t->bits);
    while (t->value[s] >= 0 && t->key[s] != key) s = (s + 1) & mask;
    return s;
}

/* radius_pairs(points, radius) -> (first, second, distance): float32 (N, 3) C-contiguous points;
 * every pair at most radius apart, first < second, as bytes of int32, int32 and float32. */
static PyObject *radius_pairs(PyObject *self, PyObject *args) {
    Py_buffer buf;
    double radius;
    if (!PyArg_ParseTuple(args, "O&d", as_float32, &buf, &radius)) return NULL;
    const float *xyz = buf.buf;
    Py_ssize_t n = buf.len / (3 * (Py_ssize_t)sizeof(float));
    PyObject *result = NULL;
    Table grid = {0}; /* cell key -> cell number */
    int32_t *slot = NULL, *start = NULL, *index = NULL;
    double *sorted = NULL;
    Pairs out = {0};
    if (!(radius > 0.0) || n >= ((Py_ssize_t)1 << 30)) { /* slot numbers < 2^31 fit an int32 */
        PyErr_SetString(PyExc_ValueError, "radius must be > 0 and the points fewer than 2^30");
        goto done;
    }
    if (buf.len && (buf.ndim != 2 || buf.shape[1] != 3)) {
        PyErr_SetString(PyExc_ValueError, "points must be (N, 3) float32");
        goto done;
    }
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (Py_ssize_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) {
            double v = xyz[3 * i + a];
            if (!isfinite(v)) {
                PyErr_SetString(PyExc_ValueError, "points must be finite");
                goto done;
            }
            if (v < lo[a]) lo[a] = v;
            if (v > hi[a]) hi[a] = v;
        }
    for (int a = 0; a < 3 && n; a++)
        if ((hi[a] - lo[a]) / radius >= (double)(AXIS_CELLS - 3)) {
            PyErr_SetString(PyExc_ValueError, "the points span more than 2^21 - 3 radii on an axis");
            goto done;
        }
    Py_ssize_t cells = 0, m = n ? n : 1;
    int no_table = table_init(&grid, n);
    slot = malloc(m * sizeof(int32_t));
    start = malloc((m + 1) * sizeof(int32_t));
    index = malloc(m * sizeof(int32_t));
    sorted = malloc(3 * m * sizeof(double));
    if (no_table || !slot || !start || !index || !sorted) {
        PyErr_NoMemory();
        goto done;
    }
    /* hash the cells, count their points, then copy the points in cell order (a counting sort):
     * the pair scan then reads each cell's coordinates contiguously */
    memset(start, 0, (m + 1) * sizeof(int32_t));
    for (Py_ssize_t i = 0; i < n; i++) {
        int64_t key = 0;
        for (int a = 2; a >= 0; a--)
            key = (key << AXIS_BITS) | ((int64_t)floor((xyz[3 * i + a] - lo[a]) / radius) + 1);
        uint64_t s = probe(&grid, key);
        if (grid.value[s] < 0) {
            grid.key[s] = key;
            grid.value[s] = (int32_t)cells++;
        }
        slot[i] = (int32_t)s;
        start[grid.value[s] + 1]++;
    }
    for (Py_ssize_t c = 0; c < cells; c++) start[c + 1] += start[c];
    for (Py_ssize_t i = 0; i < n; i++) { /* in index order within each cell */
        int32_t at = start[grid.value[slot[i]]]++;
        index[at] = (int32_t)i;
        for (int a = 0; a < 3; a++) sorted[3 * at + a] = xyz[3 * i + a];
    }
    /* the fills moved each cell's start to the next one's (start[cells] = n was not filled) */
    for (Py_ssize_t c = cells - 1; c > 0; c--) start[c] = start[c - 1];
    start[0] = 0;
    double r2 = radius * radius;
    int failed = 0;
    /* the scan touches no Python object: other threads (a multi-threaded executor's) run meanwhile */
    PyThreadState *thread = PyEval_SaveThread();
    for (Py_ssize_t s = 0; s < grid.slots && !failed; s++) {
        int32_t c = grid.value[s];
        if (c < 0) continue;
        for (int dz = 0; dz <= 1; dz++)
            for (int dy = (dz ? -1 : 0); dy <= 1; dy++)
                for (int dx = (dz || dy ? -1 : 0); dx <= 1; dx++) { /* itself and 13 forward */
                    int same = !dx && !dy && !dz;
                    int64_t key = grid.key[s] + dx + dy * AXIS_CELLS + dz * AXIS_CELLS * AXIS_CELLS;
                    uint64_t t = same ? (uint64_t)s : probe(&grid, key);
                    if (grid.value[t] < 0) continue;
                    int32_t c2 = grid.value[t];
                    Py_ssize_t a0 = start[c], a1 = start[c + 1], b1 = start[c2 + 1];
                    if (pairs_reserve(&out, (a1 - a0) * (b1 - start[c2])) < 0) {
                        failed = 1;
                        break;
                    }
                    for (Py_ssize_t a = a0; a < a1; a++) {
                        const double *p = sorted + 3 * a;
                        for (Py_ssize_t b = same ? a + 1 : start[c2]; b < b1; b++) {
                            const double *q = sorted + 3 * b;
                            double ex = p[0] - q[0], ey = p[1] - q[1], ez = p[2] - q[2];
                            double d2 = ex * ex + ey * ey + ez * ez;
                            int32_t i = index[a], j = index[b];
                            out.first[out.size] = i < j ? i : j;
                            out.second[out.size] = i < j ? j : i;
                            out.distance[out.size] = (float)sqrt(d2);
                            out.size += d2 <= r2;
                        }
                    }
                }
    }
    PyEval_RestoreThread(thread);
    if (failed) {
        PyErr_NoMemory();
        goto done;
    }
    static const char none[1]; /* y# of a NULL pointer would give None, not b"" */
    result = Py_BuildValue("(y#y#y#)", out.size ? (char *)out.first : none, out.size * (Py_ssize_t)sizeof(int32_t),
                           out.size ? (char *)out.second : none, out.size * (Py_ssize_t)sizeof(int32_t),
                           out.size ? (char *)out.distance : none, out.size * (Py_ssize_t)sizeof(float));
done:
    table_free(&grid);
    free(slot);
    free(start);
    free(index);
    free(sorted);
    free(out.first);
    free(out.second);
    free(out.distance);
    PyBuffer_Release(&buf);
    return result;
}

/* voxel_centroids(x, y, z, key, seed) -> (keys, centroids): float32 coordinate columns and int64
 * voxel keys of N points (keys < 0 left out), and N bools, true for the seed points (none given:
 * all are). The voxels holding a seed point, with the centroid of all their points: their keys
 * in the order they first appear (int64 bytes), their centroids (float32 (V, 3) bytes). Each sum
 * runs over the points in their order, in double, as numpy's bincount: the same centroids to the
 * bit. The table is sized by the seeds: with few of them, it stays in cache while every point is
 * looked up. */
static PyObject *voxel_centroids(PyObject *self, PyObject *args) {
    Py_buffer col[3], key, seed;
    if (!PyArg_ParseTuple(args, "O&O&O&O&O&", as_float32, &col[0], as_float32, &col[1], as_float32, &col[2],
                          as_int64, &key, as_bool, &seed))
        return NULL;
    Py_ssize_t n = key.len / (Py_ssize_t)sizeof(int64_t), seeds = 0;
    PyObject *result = NULL;
    Table table = {0}; /* voxel key -> voxel number */
    int64_t *keys = NULL;
    double *sums = NULL;
    float *centroids = NULL;
    if (key.len != n * (Py_ssize_t)sizeof(int64_t) || n >= INT32_MAX)
        PyErr_SetString(PyExc_ValueError, "key must be an int64 buffer of fewer than 2^31 points");
    else if (seed.len != 0 && seed.len != n)
        PyErr_SetString(PyExc_ValueError, "seed must be empty or one bool per key");
    for (int a = 0; a < 3 && !PyErr_Occurred(); a++)
        if (col[a].len != n * (Py_ssize_t)sizeof(float))
            PyErr_SetString(PyExc_ValueError, "x, y, z must be float32 buffers, one value per key");
    if (PyErr_Occurred()) goto done;
    const int64_t *k = key.buf;
    const char *is_seed = seed.len ? seed.buf : NULL;
    for (Py_ssize_t i = 0; i < n; i++) seeds += k[i] >= 0 && (!is_seed || is_seed[i]);
    Py_ssize_t voxels = 0, m = seeds ? seeds : 1;
    int no_table = table_init(&table, seeds);
    keys = malloc(m * sizeof(int64_t));
    sums = calloc(4 * m, sizeof(double)); /* x, y, z, count per voxel */
    centroids = malloc(3 * m * sizeof(float));
    if (no_table || !keys || !sums || !centroids) {
        PyErr_NoMemory();
        goto done;
    }
    PyThreadState *thread = PyEval_SaveThread(); /* no Python object below: other threads run */
    for (Py_ssize_t i = 0; i < n; i++) { /* the voxels: those of the seeds */
        if (k[i] < 0 || (is_seed && !is_seed[i])) continue;
        uint64_t s = probe(&table, k[i]);
        if (table.value[s] < 0) {
            table.key[s] = keys[voxels] = k[i];
            table.value[s] = (int32_t)voxels++;
        }
    }
    const float *xyz[3] = {col[0].buf, col[1].buf, col[2].buf};
    int64_t last_key = -1;
    int32_t voxel = -1;
    for (Py_ssize_t i = 0; i < n; i++) { /* their sums: every point of them */
        if (k[i] < 0) continue;
        if (k[i] != last_key) { /* a row of an organized cloud crosses a voxel in several pixels */
            voxel = table.value[probe(&table, k[i])];
            last_key = k[i];
        }
        if (voxel < 0) continue;
        double *sum = sums + 4 * (Py_ssize_t)voxel;
        sum[0] += xyz[0][i];
        sum[1] += xyz[1][i];
        sum[2] += xyz[2][i];
        sum[3] += 1.0;
    }
    for (Py_ssize_t v = 0; v < voxels; v++)
        for (int a = 0; a < 3; a++) centroids[3 * v + a] = (float)(sums[4 * v + a] / sums[4 * v + 3]);
    PyEval_RestoreThread(thread);
    static const char none[1]; /* y# of a NULL pointer would give None, not b"" */
    result = Py_BuildValue("(y#y#)", voxels ? (char *)keys : none, voxels * (Py_ssize_t)sizeof(int64_t),
                           voxels ? (char *)centroids : none, 3 * voxels * (Py_ssize_t)sizeof(float));
done:
    table_free(&table);
    free(keys);
    free(sums);
    free(centroids);
    for (int a = 0; a < 3; a++) PyBuffer_Release(&col[a]);
    PyBuffer_Release(&key);
    PyBuffer_Release(&seed);
    return result;
}

static int check_edges(Py_ssize_t n, const Py_buffer *first, const Py_buffer *second, Py_ssize_t edges) {
    if (first->len != second->len || (Py_ssize_t)(edges * sizeof(int32_t)) != first->len) {
        PyErr_SetString(PyExc_ValueError, "first and second must be int32 buffers of one length");
        return -1;
    }
    const int32_t *a = first->buf, *b = second->buf;
    for (Py_ssize_t e = 0; e < edges; e++)
        if (a[e] < 0 || a[e] >= n || b[e] < 0 || b[e] >= n) {
            PyErr_SetString(PyExc_IndexError, "edge index out of range");
            return -1;
        }
    return 0;
}

/* nearest_sums(n, first, second, distance, m) -> (sums, degree): for each of the n points the sum
 * of the m smallest (finite) distances of its edges (float64 bytes) and its number of edges
 * (int32 bytes); the sum is that of the degree smallest where degree < m. */
static PyObject *nearest_sums(PyObject *self, PyObject *args) {
    Py_ssize_t n, m;
    Py_buffer first, second, dist;
    if (!PyArg_ParseTuple(args, "nO&O&O&n", &n, as_int32, &first, as_int32, &second, as_float32, &dist, &m))
        return NULL;
    PyObject *result = NULL, *sums = NULL, *degree = NULL;
    float *best = NULL;
    Py_ssize_t edges = first.len / (Py_ssize_t)sizeof(int32_t);
    if (n < 0 || n >= INT32_MAX || m < 1 || m > 4096 || check_edges(n, &first, &second, edges) < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "n must be in [0, 2^31) and m in [1, 4096]");
        goto done;
    }
    if (dist.len != edges * (Py_ssize_t)sizeof(float)) {
        PyErr_SetString(PyExc_ValueError, "distance must be a float32 buffer, one per edge");
        goto done;
    }
    sums = PyBytes_FromStringAndSize(NULL, n * sizeof(double));
    degree = PyBytes_FromStringAndSize(NULL, n * sizeof(int32_t));
    best = malloc((n ? n : 1) * m * sizeof(float)); /* each point's m smallest, ascending */
    if (!sums || !degree || !best) {
        if (!PyErr_Occurred()) PyErr_NoMemory();
        goto done;
    }
    int32_t *deg = (int32_t *)PyBytes_AS_STRING(degree);
    double *sum = (double *)PyBytes_AS_STRING(sums);
    memset(deg, 0, n * sizeof(int32_t));
    for (Py_ssize_t i = 0; i < n * m; i++) best[i] = INFINITY;
    const int32_t *ends[2] = {first.buf, second.buf};
    const float *d = dist.buf;
    for (Py_ssize_t e = 0; e < edges; e++)
        for (int side = 0; side < 2; side++) {
            int32_t p = ends[side][e];
            float *row = best + (Py_ssize_t)p * m, x = d[e];
            deg[p]++;
            /* insert x into the ascending row, the largest dropping out, without branches:
             * new[k] = min(row[k], max(row[k - 1], x)), from the top down */
            for (Py_ssize_t k = m - 1; k > 0; k--) {
                float up = row[k - 1] > x ? row[k - 1] : x;
                row[k] = row[k] < up ? row[k] : up;
            }
            row[0] = row[0] < x ? row[0] : x;
        }
    for (Py_ssize_t p = 0; p < n; p++) {
        double s = 0.0;
        for (Py_ssize_t k = 0; k < (deg[p] < m ? deg[p] : m); k++) s += best[p * m + k];
        sum[p] = s;
    }
    result = PyTuple_Pack(2, sums, degree);
done:
    Py_XDECREF(sums);
    Py_XDECREF(degree);
    free(best);
    PyBuffer_Release(&first);
    PyBuffer_Release(&second);
    PyBuffer_Release(&dist);
    return result;
}

/* neighbour_sums(first, second, values, k) -> sums: for each point (values: n rows of k float64)
 * the sum of its neighbours' rows over the edges (float64 bytes, n rows of k). */
static PyObject *neighbour_sums(PyObject *self, PyObject *args) {
    Py_buffer first, second, values;
    Py_ssize_t k;
    if (!PyArg_ParseTuple(args, "O&O&O&n", as_int32, &first, as_int32, &second, as_float64, &values, &k))
        return NULL;
    PyObject *sums = NULL;
    Py_ssize_t edges = first.len / (Py_ssize_t)sizeof(int32_t);
    if (k < 1 || k > 64 || values.len % (k * (Py_ssize_t)sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "values must be float64 rows of k in [1, 64] values");
        goto done;
    }
    Py_ssize_t n = values.len / (k * (Py_ssize_t)sizeof(double));
    if (check_edges(n, &first, &second, edges) < 0) goto done;
    sums = PyBytes_FromStringAndSize(NULL, n * k * sizeof(double));
    if (!sums) goto done;
    double *out = (double *)PyBytes_AS_STRING(sums);
    const double *v = values.buf;
    const int32_t *a = first.buf, *b = second.buf;
    memset(out, 0, n * k * sizeof(double));
    for (Py_ssize_t e = 0; e < edges; e++) {
        double *oa = out + (Py_ssize_t)a[e] * k, *ob = out + (Py_ssize_t)b[e] * k;
        const double *va = v + (Py_ssize_t)a[e] * k, *vb = v + (Py_ssize_t)b[e] * k;
        for (Py_ssize_t c = 0; c < k; c++) {
            oa[c] += vb[c];
            ob[c] += va[c];
        }
    }
done:
    PyBuffer_Release(&first);
    PyBuffer_Release(&second);
    PyBuffer_Release(&values);
    return sums;
}

static int32_t find_root(int32_t *parent, int32_t i) {
    while (parent[i] != i) {
        parent[i] = parent[parent[i]]; /* path halving */
        i = parent[i];
    }
    return i;
}

/* components(first, second, keep) -> labels: connected components of the kept points (keep: n
 * bools) over the edges joining two kept points; int32 bytes, numbered in the order of their
 * lowest point index (as scipy's connected_components), -1 where not kept. */
static PyObject *components(PyObject *self, PyObject *args) {
    Py_buffer first, second, keep;
    if (!PyArg_ParseTuple(args, "O&O&O&", as_int32, &first, as_int32, &second, as_bool, &keep)) return NULL;
    Py_ssize_t n = keep.len, edges = first.len / (Py_ssize_t)sizeof(int32_t);
    PyObject *labels = NULL;
    int32_t *parent = NULL;
    if (n >= INT32_MAX || check_edges(n, &first, &second, edges) < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "fewer than 2^31 points");
        goto done;
    }
    labels = PyBytes_FromStringAndSize(NULL, n * sizeof(int32_t));
    parent = malloc((n ? n : 1) * sizeof(int32_t));
    if (!labels || !parent) {
        if (!PyErr_Occurred()) PyErr_NoMemory();
        Py_CLEAR(labels);
        goto done;
    }
    const int32_t *a = first.buf, *b = second.buf;
    const char *kept = keep.buf;
    for (Py_ssize_t i = 0; i < n; i++) parent[i] = (int32_t)i;
    for (Py_ssize_t e = 0; e < edges; e++) {
        if (!kept[a[e]] || !kept[b[e]]) continue;
        int32_t ra = find_root(parent, a[e]), rb = find_root(parent, b[e]);
        if (ra != rb) parent[ra > rb ? ra : rb] = ra < rb ? ra : rb; /* the lower index is the root */
    }
    int32_t *label = (int32_t *)PyBytes_AS_STRING(labels), count = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        int32_t r = find_root(parent, (int32_t)i);
        /* roots are their component's lowest index, so a root is met before its members */
        label[i] = !kept[i] ? -1 : r == i ? count++ : label[r];
    }
done:
    free(parent);
    PyBuffer_Release(&first);
    PyBuffer_Release(&second);
    PyBuffer_Release(&keep);
    return labels;
}

static PyMethodDef methods[] = {
    {"voxel_centroids", voxel_centroids, METH_VARARGS, "voxel_centroids(x, y, z, key, seed) -> (keys, centroids)"},
    {"radius_pairs", radius_pairs, METH_VARARGS, "radius_pairs(points, radius) -> (first, second, distance)"},
    {"nearest_sums", nearest_sums, METH_VARARGS, "nearest_sums(n, first, second, distance, m) -> (sums, degree)"},
    {"components", components, METH_VARARGS, "components(first, second, keep) -> labels"},
    {"neighbour_sums", neighbour_sums, METH_VARARGS, "neighbour_sums(first, second, values, k) -> sums"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_target",
                                    "C kernels of cloud_filter's chain (see core/target.py).",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__target(void) { return PyModule_Create(&module); }
