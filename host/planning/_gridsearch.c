/*
 * Label-setting search on an 8-connected grid with node costs: the planner's compiled kernel.
 *
 * The cost of a path is the sum of the node costs W over every node it visits, start and goal
 * included (the convention of scikit-image's MCP(..., fully_connected=True)); every move, axial or
 * diagonal, counts the same. Two searches share this file:
 *
 *   exact (A*)  stop when the goal is popped. The heuristic is admissible and consistent: a move
 *               changes the row (θ1) by at most one and the column (θ2) by at most one, so every
 *               path from node n to the goal visits each row strictly between n's row and the goal
 *               row, and likewise each column; the sum of the per-row (per-column) minima of W over
 *               those rows (columns), plus W(goal), is a lower bound on the remaining cost.
 *               h(n) = max(row bound, column bound), h(goal) = 0. With heuristic=0 it is plain
 *               Dijkstra (same result, more nodes expanded; kept for measurement).
 *   paper       the paper's flow chart (Fig. 5) literally: plain Dijkstra order, a node gets a cost
 *               only when first discovered ("adjacent nodes that are not in the list yet"), and the
 *               search stops as soon as the goal enters the open list.
 *
 * Memory per search: one state byte (open/closed and the move that reached the node) and one
 * double per node, plus the heap; pages the search never reaches are never touched.
 *
 * search(costs, start_row, start_col, goal_row, goal_col, mode, heuristic)
 *   costs: C-contiguous 2-D float64 buffer, every value finite and >= 0 (else ValueError)
 *   mode: 0 = exact (stop when the goal is popped), 1 = paper (stop when the goal is discovered)
 *   returns (cost, nodes_expanded, path) with path the bytes of an int64 array of flat indices,
 *   or None when no path joins start and goal
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    double key;
    int64_t node;
} Entry;

typedef struct {
    Entry *items;
    size_t size, capacity;
} Heap;

static int heap_push(Heap *h, double key, int64_t node) {
    if (h->size == h->capacity) {
        size_t cap = h->capacity ? 2 * h->capacity : 4096;
        Entry *grown = (Entry *)realloc(h->items, cap * sizeof(Entry));
        if (!grown) return -1;
        h->items = grown;
        h->capacity = cap;
    }
    size_t i = h->size++;
    Entry *a = h->items;
    while (i > 0) {
        size_t parent = (i - 1) >> 1;
        if (a[parent].key <= key) break;
        a[i] = a[parent];
        i = parent;
    }
    a[i].key = key;
    a[i].node = node;
    return 0;
}

static Entry heap_pop(Heap *h) {
    Entry *a = h->items;
    Entry top = a[0];
    Entry last = a[--h->size];
    size_t n = h->size, i = 0;
    for (;;) {
        size_t child = 2 * i + 1;
        if (child >= n) break;
        if (child + 1 < n && a[child + 1].key < a[child].key) child++;
        if (a[child].key >= last.key) break;
        a[i] = a[child];
        i = child;
    }
    if (n) a[i] = last;
    return top;
}

enum { UNSEEN = 0, OPEN = 1, CLOSED = 2, STATE_MASK = 3 };
static const int DR[8] = {-1, -1, -1, 0, 0, 1, 1, 1};
static const int DC[8] = {-1, 0, 1, -1, 1, -1, 0, 1};

/* Lower bounds along one axis: bound[k] = W(goal) + sum of axis minima strictly between k and the
 * goal's coordinate g; bound[g] = W(goal). */
static void axis_bounds(const double *minima, Py_ssize_t n, Py_ssize_t g, double goal_cost,
                        double *bound) {
    bound[g] = goal_cost;
    double acc = goal_cost;
    for (Py_ssize_t k = g - 1; k >= 0; k--) {
        if (k + 1 < g) acc += minima[k + 1];
        bound[k] = acc;
    }
    acc = goal_cost;
    for (Py_ssize_t k = g + 1; k < n; k++) {
        if (k - 1 > g) acc += minima[k - 1];
        bound[k] = acc;
    }
}

typedef struct {
    double cost;
    long long expanded;
    int64_t *path;
    Py_ssize_t path_len;
    int error; /* 0 ok, 1 no memory, 2 bad cost, 3 no path */
    Py_ssize_t bad_index;
} Result;

static void run_search(const double *w, Py_ssize_t rows, Py_ssize_t cols, Py_ssize_t sr,
                       Py_ssize_t sc, Py_ssize_t gr, Py_ssize_t gc, int mode, int use_heuristic,
                       Result *res) {
    const Py_ssize_t n = rows * cols;
    const int64_t start = (int64_t)sr * cols + sc, goal = (int64_t)gr * cols + gc;
    unsigned char *state = NULL;
    double *g = NULL, *hrow = NULL, *hcol = NULL;
    Heap heap = {NULL, 0, 0};
    memset(res, 0, sizeof(*res));

    hrow = (double *)calloc((size_t)rows, sizeof(double));
    hcol = (double *)calloc((size_t)cols, sizeof(double));
    if (!hrow || !hcol) goto nomem;
    {
        /* One pass over the map: validate it and take the per-row and per-column minima. */
        double *rmin = (double *)malloc((size_t)rows * sizeof(double));
        double *cmin = (double *)malloc((size_t)cols * sizeof(double));
        if (!rmin || !cmin) {
            free(rmin);
            free(cmin);
            goto nomem;
        }
        for (Py_ssize_t c = 0; c < cols; c++) cmin[c] = INFINITY;
        for (Py_ssize_t r = 0; r < rows; r++) {
            const double *row = w + r * cols;
            double m = INFINITY;
            int bad = 0; /* branch-free inner loop, so the compiler can vectorise it */
            for (Py_ssize_t c = 0; c < cols; c++) {
                const double v = row[c];
                bad |= !(v >= 0.0 && v < INFINITY); /* NaN fails both comparisons */
                m = v < m ? v : m;
                cmin[c] = v < cmin[c] ? v : cmin[c];
            }
            if (bad) {
                for (Py_ssize_t c = 0; c < cols; c++)
                    if (!(row[c] >= 0.0 && row[c] < INFINITY)) {
                        res->bad_index = r * cols + c;
                        break;
                    }
                res->error = 2;
                free(rmin);
                free(cmin);
                goto done;
            }
            rmin[r] = m;
        }
        if (use_heuristic && mode == 0) {
            axis_bounds(rmin, rows, gr, w[goal], hrow);
            axis_bounds(cmin, cols, gc, w[goal], hcol);
        }
        free(rmin);
        free(cmin);
    }

    state = (unsigned char *)calloc((size_t)n, 1);
    g = (double *)malloc((size_t)n * sizeof(double));
    if (!state || !g) goto nomem;

    g[start] = w[start];
    state[start] = OPEN;
    if (mode == 1 && start == goal) goto found;
    {
        double h0 = (start == goal) ? 0.0 : fmax(hrow[sr], hcol[sc]);
        if (heap_push(&heap, g[start] + h0, start)) goto nomem;
    }
    while (heap.size) {
        Entry e = heap_pop(&heap);
        int64_t u = e.node;
        if ((state[u] & STATE_MASK) == CLOSED) continue; /* stale duplicate */
        state[u] = (unsigned char)((state[u] & ~STATE_MASK) | CLOSED);
        res->expanded++;
        if (mode == 0 && u == goal) goto found;
        const Py_ssize_t ur = (Py_ssize_t)(u / cols), uc = (Py_ssize_t)(u % cols);
        const double gu = g[u];
        for (int d = 0; d < 8; d++) {
            const Py_ssize_t vr = ur + DR[d], vc = uc + DC[d];
            if (vr < 0 || vr >= rows || vc < 0 || vc >= cols) continue;
            const int64_t v = (int64_t)vr * cols + vc;
            const unsigned char s = state[v] & STATE_MASK;
            if (s == CLOSED) continue;
            const double cand = gu + w[v];
            if (s == OPEN && (mode == 1 || cand >= g[v])) continue;
            g[v] = cand;
            state[v] = (unsigned char)(OPEN | (d << 2));
            if (mode == 1 && v == goal) goto found;
            const double h = (v == goal) ? 0.0 : fmax(hrow[vr], hcol[vc]);
            if (heap_push(&heap, cand + h, v)) goto nomem;
        }
    }
    res->error = 3;
    goto done;

found : {
    Py_ssize_t len = 1;
    for (int64_t v = goal; v != start; len++) {
        int d = state[v] >> 2;
        v -= (int64_t)DR[d] * cols + DC[d];
    }
    res->path = (int64_t *)malloc((size_t)len * sizeof(int64_t));
    if (!res->path) goto nomem;
    res->path_len = len;
    int64_t v = goal;
    for (Py_ssize_t k = len - 1; k >= 0; k--) {
        res->path[k] = v;
        if (k) {
            int d = state[v] >> 2;
            v -= (int64_t)DR[d] * cols + DC[d];
        }
    }
    res->cost = g[goal];
    goto done;
}
nomem:
    res->error = 1;
done:
    free(state);
    free(g);
    free(hrow);
    free(hcol);
    free(heap.items);
}

static PyObject *search(PyObject *self, PyObject *args) {
    PyObject *obj;
    Py_ssize_t sr, sc, gr, gc;
    int mode, use_heuristic;
    (void)self;
    if (!PyArg_ParseTuple(args, "Onnnnip", &obj, &sr, &sc, &gr, &gc, &mode, &use_heuristic))
        return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) return NULL;
    PyObject *out = NULL;
    if (view.ndim != 2 || view.itemsize != 8 || !view.format || strcmp(view.format, "d") != 0) {
        PyErr_SetString(PyExc_ValueError, "costs must be a C-contiguous 2-D float64 array");
        goto release;
    }
    const Py_ssize_t rows = view.shape[0], cols = view.shape[1];
    if (rows < 1 || cols < 1) {
        PyErr_SetString(PyExc_ValueError, "costs must not be empty");
        goto release;
    }
    if (sr < 0 || sr >= rows || sc < 0 || sc >= cols || gr < 0 || gr >= rows || gc < 0 || gc >= cols) {
        PyErr_SetString(PyExc_IndexError, "start or goal lies outside the cost array");
        goto release;
    }
    if (mode != 0 && mode != 1) {
        PyErr_SetString(PyExc_ValueError, "mode must be 0 (exact) or 1 (paper)");
        goto release;
    }
    Result res;
    Py_BEGIN_ALLOW_THREADS;
    run_search((const double *)view.buf, rows, cols, sr, sc, gr, gc, mode, use_heuristic, &res);
    Py_END_ALLOW_THREADS;
    switch (res.error) {
    case 0:
        out = Py_BuildValue("dLy#", res.cost, res.expanded, (const char *)res.path,
                            res.path_len * (Py_ssize_t)sizeof(int64_t));
        break;
    case 1:
        PyErr_NoMemory();
        break;
    case 2:
        PyErr_Format(PyExc_ValueError,
                     "costs must be finite and non-negative; node (%zd, %zd) is not",
                     res.bad_index / cols, res.bad_index % cols);
        break;
    default: /* no path: None, and the Python wrapper raises its own error */
        out = Py_NewRef(Py_None);
    }
    free(res.path);
release:
    PyBuffer_Release(&view);
    return out;
}

static PyMethodDef methods[] = {
    {"search", search, METH_VARARGS,
     "search(costs, start_row, start_col, goal_row, goal_col, mode, heuristic) -> "
     "(cost, nodes_expanded, path_bytes)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_gridsearch",
                                    "Compiled grid search kernel of host.planning.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__gridsearch(void) { return PyModule_Create(&module); }
