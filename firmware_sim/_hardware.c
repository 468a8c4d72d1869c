/*
 * The rig's hardware between two control interrupts, compiled: motors + arm for `substeps` RK4
 * steps under latched duties, with the energy integrals. It is the same model as
 * firmware_sim/plant.py and firmware_sim/motor.py, written out in C for speed; the tests compare
 * the two to rounding (tests/test_rig.py), and plant.py is the one proven against a symbolic
 * Lagrangian. See those modules for the derivation.
 *
 * run(state, params, duty, substeps, dt) -> (state, energies, supply_currents)
 *   state:    (q0, q1, q2, w0, w1, w2)
 *   params:   (m1, m2, l1, l2, g, jr0, jr1, jr2, visc0, visc1, visc2, coul0, coul1, coul2, eps,
 *              torque_per_amp (N·kt), efficiency, gear_eps, supply_v, resistance, emf_per_rad_s (ke·N),
 *              quiescent_a)
 *   duty:     (d0, d1, d2)
 *   returns the new state, (supply, copper, shaft, joint, friction) energies in J over the call
 *   (trapezoidal over the steps), and the supply current after each step (A).
 *
 * The joint torques follow motor.py's gearbox law in every RK4 stage: i = (d·V_s − ke·N·ω)/R,
 * τ = N·kt·i·η_eff with η_eff = η + (1/η − η)·max(0, −tanh(sgn(i)·ω/ε)).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

typedef struct {
    double m1, m2, l1, l2, g, jr[3], visc[3], coul[3], eps, n_kt, eta, gear_eps, vs, r, emf, quiescent;
    double backdrive; /* 1/η − η */
} Params;

/* Winding current (A) and gearbox output torque (N·m) of one joint at duty d, joint velocity w. */
static double joint_torque(const Params *p, double d, double w, double *current) {
    const double i = (d * p->vs - p->emf * w) / p->r;
    double eta = p->eta;
    if (i != 0.0) {
        const double x = (i > 0.0 ? w : -w) / p->gear_eps;
        if (x < 0.0) eta += p->backdrive * -tanh(x); /* max(0, −tanh x): nonzero only for x < 0 */
    }
    *current = i;
    return p->n_kt * i * eta;
}

static void accel(const Params *p, const double s[6], const double duty[3], double out[3]) {
    const double c1 = cos(s[1]), s1 = sin(s[1]), c2 = cos(s[2]), s2 = sin(s[2]);
    const double c12 = cos(s[1] + s[2]), s12 = sin(s[1] + s[2]);
    const double rho = p->l1 * c1 + p->l2 * c12, z = p->l1 * s1 + p->l2 * s12;
    const double m00 = p->m1 * p->l1 * p->l1 * c1 * c1 + p->m2 * rho * rho + p->jr[0];
    const double m12 = p->m2 * (p->l2 * p->l2 + p->l1 * p->l2 * c2);
    const double m11 =
        p->m1 * p->l1 * p->l1 + p->m2 * (p->l1 * p->l1 + p->l2 * p->l2 + 2.0 * p->l1 * p->l2 * c2) + p->jr[1];
    const double m22 = p->m2 * p->l2 * p->l2 + p->jr[2];
    const double d00_1 = -p->m1 * p->l1 * p->l1 * 2.0 * s1 * c1 - 2.0 * p->m2 * rho * z;
    const double d00_2 = -2.0 * p->m2 * rho * p->l2 * s12;
    const double d11_2 = -2.0 * p->m2 * p->l1 * p->l2 * s2;
    const double d12_2 = -p->m2 * p->l1 * p->l2 * s2;
    const double w0 = s[3], w1 = s[4], w2 = s[5];
    const double cor0 = d00_1 * w0 * w1 + d00_2 * w0 * w2;
    const double cor1 = -0.5 * d00_1 * w0 * w0 + d11_2 * w1 * w2 + d12_2 * w2 * w2;
    const double cor2 = -0.5 * d00_2 * w0 * w0 - 0.5 * d11_2 * w1 * w1;
    const double elbow = p->m2 * p->g * p->l2 * c12;
    const double g1 = (p->m1 + p->m2) * p->g * p->l1 * c1 + elbow;
    double r[3];
    const double w[3] = {w0, w1, w2};
    const double cor[3] = {cor0, cor1, cor2}, grav[3] = {0.0, g1, elbow};
    for (int j = 0; j < 3; j++) {
        const double friction = p->visc[j] * w[j] + p->coul[j] * tanh(w[j] / p->eps);
        double i;
        r[j] = joint_torque(p, duty[j], w[j], &i) - cor[j] - grav[j] - friction;
    }
    const double det = m11 * m22 - m12 * m12;
    out[0] = r[0] / m00;
    out[1] = (m22 * r[1] - m12 * r[2]) / det;
    out[2] = (m11 * r[2] - m12 * r[1]) / det;
}

static void rk4(const Params *p, double s[6], const double duty[3], double dt) {
    double a[3], b[3], c[3], d[3], s2[6], s3[6], s4[6];
    const double h = 0.5 * dt;
    accel(p, s, duty, a);
    for (int j = 0; j < 3; j++) {
        s2[j] = s[j] + h * s[j + 3];
        s2[j + 3] = s[j + 3] + h * a[j];
    }
    accel(p, s2, duty, b);
    for (int j = 0; j < 3; j++) {
        s3[j] = s[j] + h * s2[j + 3];
        s3[j + 3] = s[j + 3] + h * b[j];
    }
    accel(p, s3, duty, c);
    for (int j = 0; j < 3; j++) {
        s4[j] = s[j] + dt * s3[j + 3];
        s4[j + 3] = s[j + 3] + dt * c[j];
    }
    accel(p, s4, duty, d);
    const double k = dt / 6.0;
    for (int j = 0; j < 3; j++) {
        const double q = s[j] + k * (s[j + 3] + 2 * s2[j + 3] + 2 * s3[j + 3] + s4[j + 3]);
        const double w = s[j + 3] + k * (a[j] + 2 * b[j] + 2 * c[j] + d[j]);
        s[j] = q;
        s[j + 3] = w;
    }
}

typedef struct {
    double supply_w, copper_w, shaft_w, joint_w, friction_w, supply_a;
} Sample;

static Sample measure(const Params *p, const double s[6], const double duty[3]) {
    Sample m = {0, 0, 0, 0, 0, p->quiescent};
    for (int j = 0; j < 3; j++) {
        const double w = s[j + 3];
        double i;
        const double tau = joint_torque(p, duty[j], w, &i);
        m.copper_w += i * i * p->r;
        m.shaft_w += p->emf * w * i;
        m.supply_a += duty[j] * i;
        m.joint_w += tau * w;
        m.friction_w += (p->visc[j] * w + p->coul[j] * tanh(w / p->eps)) * w;
    }
    m.supply_w = p->vs * m.supply_a;
    return m;
}

static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd items", what, n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        out[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, k));
        if (out[k] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *run(PyObject *self, PyObject *args) {
    PyObject *state_obj, *params_obj, *duty_obj;
    int substeps;
    double dt;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOid", &state_obj, &params_obj, &duty_obj, &substeps, &dt)) return NULL;
    double s[6], raw[22], duty[3];
    if (read_doubles(state_obj, s, 6, "state") || read_doubles(params_obj, raw, 22, "params") ||
        read_doubles(duty_obj, duty, 3, "duty"))
        return NULL;
    if (substeps < 1 || substeps > 1000 || !(dt > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "substeps must be 1..1000 and dt positive");
        return NULL;
    }
    if (!(raw[16] > 0.0 && raw[16] <= 1.0) || !(raw[17] > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "efficiency must be in (0, 1] and gear_eps positive");
        return NULL;
    }
    Params p = {raw[0], raw[1], raw[2], raw[3], raw[4], {raw[5], raw[6], raw[7]},
                {raw[8], raw[9], raw[10]}, {raw[11], raw[12], raw[13]}, raw[14], raw[15], raw[16],
                raw[17], raw[18], raw[19], raw[20], raw[21], 1.0 / raw[16] - raw[16]};
    double e[5] = {0, 0, 0, 0, 0};
    PyObject *currents = PyTuple_New(substeps);
    if (!currents) return NULL;
    Sample before = measure(&p, s, duty);
    for (int k = 0; k < substeps; k++) {
        rk4(&p, s, duty, dt);
        Sample after = measure(&p, s, duty);
        e[0] += 0.5 * (before.supply_w + after.supply_w) * dt;
        e[1] += 0.5 * (before.copper_w + after.copper_w) * dt;
        e[2] += 0.5 * (before.shaft_w + after.shaft_w) * dt;
        e[3] += 0.5 * (before.joint_w + after.joint_w) * dt;
        e[4] += 0.5 * (before.friction_w + after.friction_w) * dt;
        PyTuple_SET_ITEM(currents, k, PyFloat_FromDouble(after.supply_a));
        before = after;
    }
    return Py_BuildValue("(dddddd)(ddddd)N", s[0], s[1], s[2], s[3], s[4], s[5], e[0], e[1], e[2], e[3],
                         e[4], currents);
}

static PyMethodDef methods[] = {
    {"run", run, METH_VARARGS, "run(state, params, duty, substeps, dt) -> (state, energies, supply_currents)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_hardware", "Compiled hardware step of the rig.",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__hardware(void) { return PyModule_Create(&module); }
