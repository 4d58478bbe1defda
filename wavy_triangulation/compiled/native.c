/* Compiled hot paths of wavy_triangulation: loops over a few hundred rows that numpy runs as hundreds of small
 * calls, each holding the GIL. Each function is the kernel of a numpy reference kept in the Python module that
 * calls it (wavy_triangulation/compiled/<name>_kernels.py says which).
 *
 * The GIL: the view threads' kernels (patches, NCC, alignment) release it around their loops, so the frame
 * thread runs meanwhile. The frame thread's kernels (tens to hundreds of microseconds) keep it: a thread that
 * releases the GIL must take it back, and while a view thread runs Python that can wait for a whole switch
 * interval (5 ms); measured, the released versions were slower in the pipeline than in isolation.
 *
 * Arrays come in through the buffer protocol (C-contiguous, the dtype the Python wrapper checked); shapes come
 * as integers, and each buffer's length is checked against them here. No numpy C API: the extension builds
 * against Python's headers alone.
 *
 * Build flags: -ffp-contract=off (setup.py), so that a * b + c is never fused: the float32 patch sampling is
 * the same operations in the same order as numpy's, bit for bit.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static int check_len(const Py_buffer *b, Py_ssize_t items, Py_ssize_t itemsize, const char *name) {
    if (b->len != items * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, items * itemsize);
        return 0;
    }
    return 1;
}

static double clampd(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }
static Py_ssize_t clampi(Py_ssize_t v, Py_ssize_t lo, Py_ssize_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* ---------------------------------------------------------------- patches (vision.lk_tracker) */

/* Bilinear patch (size x size) float32 of grey img (h x w) centred on (x, y), as lk_tracker.sample_patches_numpy:
 * every sample shares the centre's sub-pixel fraction, the border is replicated, a non-finite coordinate is
 * moved to -1e6. */
static void patch_into(float *out, const uint8_t *img, Py_ssize_t h, Py_ssize_t w, double x, double y, int size,
                       float *row0) {
    if (!isfinite(x)) x = -1e6;
    if (!isfinite(y)) y = -1e6;
    double cx = x - (size - 1) / 2.0, cy = y - (size - 1) / 2.0;
    double fbx = floor(cx), fby = floor(cy);
    float fx = (float)(cx - fbx), fy = (float)(cy - fby);
    double lo = -size - 2, hi = (double)(h > w ? h : w) + 2;
    Py_ssize_t bx = (Py_ssize_t)clampd(fbx, lo, hi), by = (Py_ssize_t)clampd(fby, lo, hi);
    for (int r = 0; r <= size; r++) {
        const uint8_t *row = img + clampi(by + r, 0, h - 1) * w;
        float prev = (float)row[clampi(bx, 0, w - 1)];
        for (int c = 0; c < size; c++) {
            float next = (float)row[clampi(bx + c + 1, 0, w - 1)];
            float across = prev + fx * (next - prev);
            if (r > 0) out[(r - 1) * size + c] = row0[c] + fy * (across - row0[c]);
            row0[c] = across;
            prev = next;
        }
    }
}

static PyObject *sample_patches(PyObject *self, PyObject *args) {
    Py_buffer img, pts, out;
    Py_ssize_t h, w, n;
    int size;
    if (!PyArg_ParseTuple(args, "y*nny*niw*", &img, &h, &w, &pts, &n, &size, &out)) return NULL;
    PyObject *ret = NULL;
    if (check_len(&img, h * w, 1, "image") && check_len(&pts, n * 2, 8, "points")
        && check_len(&out, n * size * size, 4, "out") && size > 0 && size <= 255) {
        float row0[256];
        const double *p = pts.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++)
            patch_into((float *)out.buf + i * size * size, img.buf, h, w, p[2 * i], p[2 * i + 1], size, row0);
        Py_END_ALLOW_THREADS
        ret = Py_NewRef(Py_None);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "patch size must be in 1..255");
    }
    PyBuffer_Release(&img);
    PyBuffer_Release(&pts);
    PyBuffer_Release(&out);
    return ret;
}

static PyObject *ncc(PyObject *self, PyObject *args) {
    Py_buffer a, b, out;
    Py_ssize_t n, k;
    if (!PyArg_ParseTuple(args, "y*y*nnw*", &a, &b, &n, &k, &out)) return NULL;
    PyObject *ret = NULL;
    if (check_len(&a, n * k, 4, "a") && check_len(&b, n * k, 4, "b") && check_len(&out, n, 4, "out")) {
        const float *pa = a.buf, *pb = b.buf;
        float *o = out.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            const float *ra = pa + i * k, *rb = pb + i * k;
            double ma = 0, mb = 0, saa = 0, sbb = 0, sab = 0;
            for (Py_ssize_t j = 0; j < k; j++) { ma += ra[j]; mb += rb[j]; }
            ma /= k;
            mb /= k;
            for (Py_ssize_t j = 0; j < k; j++) {
                double da = ra[j] - ma, db = rb[j] - mb;
                saa += da * da;
                sbb += db * db;
                sab += da * db;
            }
            double den = sqrt(saa * sbb);
            o[i] = den > 1e-3 * k ? (float)(sab / (den > 1e-12 ? den : 1e-12)) : 0.0f;
        }
        Py_END_ALLOW_THREADS
        ret = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&a);
    PyBuffer_Release(&b);
    PyBuffer_Release(&out);
    return ret;
}

/* Translation-only inverse-compositional alignment (Baker & Matthews 2004, section 3.2) of each point to its
 * standardised template, lk_tracker._refine_to_templates_numpy per point. */
static PyObject *refine_to_templates(PyObject *self, PyObject *args) {
    Py_buffer img, pts, tpl, steps, textured, out, ok, sim;
    Py_ssize_t h, w, n;
    int size, iterations;
    double max_shift, tolerance;
    if (!PyArg_ParseTuple(args, "y*nny*ny*y*y*iiddw*w*w*", &img, &h, &w, &pts, &n, &tpl, &steps, &textured, &size,
                          &iterations, &max_shift, &tolerance, &out, &ok, &sim))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t k = (Py_ssize_t)size * size;
    if (check_len(&img, h * w, 1, "image") && check_len(&pts, n * 2, 8, "points")
        && check_len(&tpl, n * k, 4, "standardised") && check_len(&steps, n * 2 * k, 4, "steps")
        && check_len(&textured, n, 1, "textured") && check_len(&out, n * 2, 8, "out")
        && check_len(&ok, n, 1, "ok") && check_len(&sim, n, 4, "similarity") && size > 0 && size <= 255) {
        const double *p = pts.buf;
        const float *t = tpl.buf, *s = steps.buf;
        const uint8_t *tex = textured.buf;
        double *o = out.buf;
        uint8_t *okp = ok.buf;
        float *simp = sim.buf;
        float *patch = malloc(sizeof(float) * (size_t)k);
        if (!patch) {
            PyErr_NoMemory();
        } else {
            float row0[256];
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t i = 0; i < n; i++) {
                double x0 = p[2 * i], y0 = p[2 * i + 1];
                o[2 * i] = x0;
                o[2 * i + 1] = y0;
                okp[i] = 0;
                simp[i] = -1.0f;
                if (!(tex[i] && isfinite(x0) && isfinite(y0))) continue;
                double x = x0, y = y0, step = INFINITY, similarity = -1.0;
                const float *ti = t + i * k, *s0 = s + i * 2 * k, *s1 = s0 + k;
                for (int it = 0; it < iterations; it++) {
                    patch_into(patch, img.buf, h, w, x, y, size, row0);
                    double mean = 0, var = 0;
                    for (Py_ssize_t j = 0; j < k; j++) mean += patch[j];
                    mean /= k;
                    for (Py_ssize_t j = 0; j < k; j++) var += (patch[j] - mean) * (patch[j] - mean);
                    double sd = sqrt(var / k);
                    double scale = 1.0 / (sd > 1e-3 ? sd : 1e-3);
                    double dx = 0, dy = 0, sse = 0;
                    for (Py_ssize_t j = 0; j < k; j++) {
                        double e = (patch[j] - mean) * scale - ti[j];
                        dx += s0[j] * e;
                        dy += s1[j] * e;
                        sse += e * e;
                    }
                    x -= dx;
                    y -= dy;
                    step = hypot(dx, dy);
                    similarity = 1.0 - 0.5 * sse / k;
                    if (step < tolerance) break;
                }
                if (step < tolerance && hypot(x - x0, y - y0) <= max_shift) {
                    o[2 * i] = x;
                    o[2 * i + 1] = y;
                    okp[i] = 1;
                    simp[i] = (float)similarity;
                }
            }
            Py_END_ALLOW_THREADS
            free(patch);
            ret = Py_NewRef(Py_None);
        }
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "patch size must be in 1..255");
    }
    PyBuffer_Release(&img);
    PyBuffer_Release(&pts);
    PyBuffer_Release(&tpl);
    PyBuffer_Release(&steps);
    PyBuffer_Release(&textured);
    PyBuffer_Release(&out);
    PyBuffer_Release(&ok);
    PyBuffer_Release(&sim);
    return ret;
}

/* ---------------------------------------------------- robust affine field (estimation.shared_distortion) */

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    if (isnan(x) || isnan(y)) return isnan(x) - isnan(y);  /* NaN last, as numpy's sort */
    return (x > y) - (x < y);
}

/* np.median of x (n >= 1), sorting x in place: NaN if any value is NaN, as np.median. */
static double median_inplace(double *x, Py_ssize_t n) {
    qsort(x, (size_t)n, sizeof(double), cmp_double);
    if (isnan(x[n - 1])) return NAN;
    Py_ssize_t h = n / 2;
    return n % 2 ? x[h] : 0.5 * (x[h - 1] + x[h]);
}

/* a^-1 b for a (p x p) and b (p x q), Gaussian elimination with partial pivoting; a and b are overwritten,
 * the result is in b. */
static void solve_small(double *a, double *b, int p, int q) {
    for (int c = 0; c < p; c++) {
        int piv = c;
        for (int r = c + 1; r < p; r++)
            if (fabs(a[r * p + c]) > fabs(a[piv * p + c])) piv = r;
        if (piv != c) {
            for (int k = 0; k < p; k++) { double t = a[c * p + k]; a[c * p + k] = a[piv * p + k]; a[piv * p + k] = t; }
            for (int k = 0; k < q; k++) { double t = b[c * q + k]; b[c * q + k] = b[piv * q + k]; b[piv * q + k] = t; }
        }
        for (int r = c + 1; r < p; r++) {
            double f = a[r * p + c] / a[c * p + c];
            for (int k = c; k < p; k++) a[r * p + k] -= f * a[c * p + k];
            for (int k = 0; k < q; k++) b[r * q + k] -= f * b[c * q + k];
        }
    }
    for (int c = p - 1; c >= 0; c--)
        for (int k = 0; k < q; k++) {
            double s = b[c * q + k];
            for (int j = c + 1; j < p; j++) s -= a[c * p + j] * b[j * q + k];
            b[c * q + k] = s / a[c * p + c];
        }
}

/* design rows: 1, x - cx, y - cy (affine) or 1 */
static void design_row(const double *anchors, Py_ssize_t i, const double *centre, int p, double *d) {
    d[0] = 1.0;
    if (p == 3) {
        d[1] = anchors[2 * i] - centre[0];
        d[2] = anchors[2 * i + 1] - centre[1];
    }
}

/* the weighted ridge least squares: coef (p x 2) and the normal matrix (p x p) */
static void weighted_fit(const double *anchors, const double *res, const double *wt, Py_ssize_t n,
                         const double *centre, int p, const double *ridge, double *coef, double *normal) {
    double d[3], a[9], sw = 0;
    memset(normal, 0, sizeof(double) * 9);
    memset(coef, 0, sizeof(double) * 6);
    for (Py_ssize_t i = 0; i < n; i++) {
        design_row(anchors, i, centre, p, d);
        sw += wt[i];
        for (int j = 0; j < p; j++) {
            double wj = d[j] * wt[i];
            for (int k = 0; k < p; k++) normal[j * p + k] += wj * d[k];
            coef[j * 2] += wj * res[2 * i];
            coef[j * 2 + 1] += wj * res[2 * i + 1];
        }
    }
    for (int j = 0; j < p; j++) normal[j * p + j] += ridge[j] * sw / n;
    memcpy(a, normal, sizeof(double) * 9);
    solve_small(a, coef, p, 2);
}

static void rest_of(const double *anchors, const double *res, Py_ssize_t i, const double *centre, int p,
                    const double *coef, double *r0, double *r1) {
    double d[3];
    design_row(anchors, i, centre, p, d);
    *r0 = res[2 * i];
    *r1 = res[2 * i + 1];
    for (int j = 0; j < p; j++) {
        *r0 -= d[j] * coef[j * 2];
        *r1 -= d[j] * coef[j * 2 + 1];
    }
}

/* The robust (Tukey biweight IRLS) affine or shift-only field, shared_distortion.fit_affine_numpy. */
static PyObject *fit_affine(PyObject *self, PyObject *args) {
    Py_buffer anchors, residuals, base, centre_b, coef_b, w_b, lev_b;
    Py_ssize_t n;
    int affine, iterations, min_anchors;
    double ridge_px2, tukey_c;
    if (!PyArg_ParseTuple(args, "y*y*y*npdidiw*w*w*w*", &anchors, &residuals, &base, &n, &affine, &ridge_px2,
                          &iterations, &tukey_c, &min_anchors, &centre_b, &coef_b, &w_b, &lev_b))
        return NULL;
    PyObject *ret = NULL;
    double sigma = NAN;
    if (n >= 1 && check_len(&anchors, n * 2, 8, "anchors") && check_len(&residuals, n * 2, 8, "residuals")
        && check_len(&base, n, 8, "base") && check_len(&centre_b, 2, 8, "centre")
        && check_len(&coef_b, 6, 8, "coef") && check_len(&w_b, n, 8, "weights") && check_len(&lev_b, n, 8, "leverage")) {
        const double *an = anchors.buf, *rs = residuals.buf, *bs = base.buf;
        double *centre = centre_b.buf, *full = coef_b.buf, *wt = w_b.buf, *lev = lev_b.buf;
        double *err = malloc(sizeof(double) * (size_t)(4 * n));
        if (!err) {
            PyErr_NoMemory();
        } else {
                        int p = affine ? 3 : 1;
            double ridge[3] = {0.0, ridge_px2, ridge_px2}, coef[6], normal[9];
            double root = sqrt(2.0 * log(2.0));
            centre[0] = centre[1] = 0.0;
            for (Py_ssize_t i = 0; i < n; i++) { centre[0] += an[2 * i]; centre[1] += an[2 * i + 1]; }
            centre[0] /= n;
            centre[1] /= n;
            memcpy(wt, bs, sizeof(double) * (size_t)n);
            for (int it = 0; it <= iterations; it++) {
                weighted_fit(an, rs, wt, n, centre, p, ridge, coef, normal);
                for (Py_ssize_t i = 0; i < n; i++) {
                    double r0, r1;
                    rest_of(an, rs, i, centre, p, coef, &r0, &r1);
                    err[n + i] = err[i] = sqrt(r0 * r0 + r1 * r1);
                }
                double scale = median_inplace(err + n, n) / root;
                double cut = tukey_c * scale > 1e-9 ? tukey_c * scale : 1e-9;
                Py_ssize_t nonzero = 0;
                for (Py_ssize_t i = 0; i < n; i++) {
                    double u = err[i] / cut;
                    wt[i] = bs[i] * (u < 1.0 ? (1.0 - u * u) * (1.0 - u * u) : 0.0);
                    nonzero += wt[i] != 0.0;
                }
                if (nonzero < min_anchors) {
                    memcpy(wt, bs, sizeof(double) * (size_t)n);
                    break;
                }
            }
            weighted_fit(an, rs, wt, n, centre, p, ridge, coef, normal);
            double inv[9] = {0}, a[9];
            for (int j = 0; j < p; j++) inv[j * p + j] = 1.0;
            memcpy(a, normal, sizeof(double) * 9);
            solve_small(a, inv, p, p);
            for (Py_ssize_t i = 0; i < n; i++) {
                double d[3], s = 0;
                design_row(an, i, centre, p, d);
                for (int j = 0; j < p; j++)
                    for (int k = 0; k < p; k++) s += d[j] * wt[i] * inv[j * p + k] * d[k];
                lev[i] = s;
            }
            memset(full, 0, sizeof(double) * 6);
            memcpy(full, coef, sizeof(double) * (size_t)(2 * p));
            /* sigma: 1.4826 x the median absolute deviation of what the field leaves, both axes pooled */
            double *r0 = err, *r1 = err + n, *tmp = err + 2 * n;
            for (Py_ssize_t i = 0; i < n; i++) rest_of(an, rs, i, centre, p, coef, &r0[i], &r1[i]);
            memcpy(tmp, r0, sizeof(double) * (size_t)n);
            double m0 = median_inplace(tmp, n);
            memcpy(tmp, r1, sizeof(double) * (size_t)n);
            double m1 = median_inplace(tmp, n);
            for (Py_ssize_t i = 0; i < n; i++) {
                tmp[2 * i] = fabs(r0[i] - m0);
                tmp[2 * i + 1] = fabs(r1[i] - m1);
            }
            sigma = 1.4826 * median_inplace(tmp, 2 * n);
                        free(err);
            ret = Py_NewRef(Py_None);
        }
    }
    PyBuffer_Release(&anchors);
    PyBuffer_Release(&residuals);
    PyBuffer_Release(&base);
    PyBuffer_Release(&centre_b);
    PyBuffer_Release(&coef_b);
    PyBuffer_Release(&w_b);
    PyBuffer_Release(&lev_b);
    if (ret) {
        Py_DECREF(ret);
        return PyFloat_FromDouble(sigma);
    }
    return NULL;
}

/* ------------------------------------------------------- distortion shape (estimation.distortion_shape) */

/* Bilinear interpolation of grid (ny x nx) between cell centres, constant beyond the outermost; 1 at a NaN
 * pixel: DistortionShape.scale_at_numpy, the same float64 operations in the same order. */
static PyObject *scale_at(PyObject *self, PyObject *args) {
    Py_buffer grid, pixels, out;
    Py_ssize_t ny, nx, n;
    double width, height;
    if (!PyArg_ParseTuple(args, "y*nnddy*nw*", &grid, &ny, &nx, &width, &height, &pixels, &n, &out)) return NULL;
    PyObject *ret = NULL;
    if (check_len(&grid, ny * nx, 8, "grid") && check_len(&pixels, n * 2, 8, "pixels") && check_len(&out, n, 8, "out")) {
        const double *g = grid.buf, *px = pixels.buf;
        double *o = out.buf;
                double sx = nx / width, sy = ny / height;
        Py_ssize_t imax = nx - 2 > 0 ? nx - 2 : 0, jmax = ny - 2 > 0 ? ny - 2 : 0;
        for (Py_ssize_t k = 0; k < n; k++) {
            double x = px[2 * k], y = px[2 * k + 1];
            if (!(isfinite(x) && isfinite(y))) { o[k] = 1.0; continue; }
            double fx = clampd(x * sx - 0.5, 0.0, nx - 1.0), fy = clampd(y * sy - 0.5, 0.0, ny - 1.0);
            Py_ssize_t i0 = (Py_ssize_t)fx, j0 = (Py_ssize_t)fy;
            i0 = i0 < imax ? i0 : imax;
            j0 = j0 < jmax ? j0 : jmax;
            Py_ssize_t i1 = i0 + 1 < nx - 1 ? i0 + 1 : nx - 1, j1 = j0 + 1 < ny - 1 ? j0 + 1 : ny - 1;
            double tx = fx - i0, ty = fy - j0;
            double top = g[j0 * nx + i0] * (1.0 - tx) + g[j0 * nx + i1] * tx;
            double bottom = g[j1 * nx + i0] * (1.0 - tx) + g[j1 * nx + i1] * tx;
            o[k] = top * (1.0 - ty) + bottom * ty;
        }
                ret = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&grid);
    PyBuffer_Release(&pixels);
    PyBuffer_Release(&out);
    return ret;
}

/* ------------------------------------------------ accumulators (estimation.track_accumulator, world_...) */

/* A, b, c, n of frames pixels (M, F, V, 2) under eq. 40's IRLS weights g C + (1 - g) P about flat (M, V, 2),
 * times weights (M, V): TrackAccumulator._mixture_stats_numpy. */
static PyObject *mixture_stats(PyObject *self, PyObject *args) {
    Py_buffer pixels, flat, weights, core, tail, gap, log_odds, mixture, a_b, b_b, c_b, n_b;
    Py_ssize_t mc, fc, vc;
    if (!PyArg_ParseTuple(args, "y*nnny*y*y*y*y*y*y*w*w*w*w*", &pixels, &mc, &fc, &vc, &flat, &weights, &core, &tail,
                          &gap, &log_odds, &mixture, &a_b, &b_b, &c_b, &n_b))
        return NULL;
    PyObject *ret = NULL;
    if (check_len(&pixels, mc * fc * vc * 2, 8, "pixels") && check_len(&flat, mc * vc * 2, 8, "flat")
        && check_len(&weights, mc * vc, 8, "weights") && check_len(&core, vc * 4, 8, "core")
        && check_len(&tail, vc * 4, 8, "tail") && check_len(&gap, vc * 4, 8, "gap")
        && check_len(&log_odds, vc, 8, "log_odds") && check_len(&mixture, vc, 1, "mixture")
        && check_len(&a_b, mc * vc * 4, 8, "A") && check_len(&b_b, mc * vc * 2, 8, "b")
        && check_len(&c_b, mc * vc, 8, "c") && check_len(&n_b, mc * vc, 8, "n")) {
        const double *px = pixels.buf, *fl = flat.buf, *wt = weights.buf, *C = core.buf, *T = tail.buf, *D = gap.buf;
        const double *lo = log_odds.buf;
        const uint8_t *mix = mixture.buf;
        double *A = a_b.buf, *B = b_b.buf, *Cq = c_b.buf, *N = n_b.buf;
                for (Py_ssize_t m = 0; m < mc; m++)
            for (Py_ssize_t v = 0; v < vc; v++) {
                double w = wt[m * vc + v], root = sqrt(w);
                const double *c4 = C + 4 * v, *t4 = T + 4 * v, *d4 = D + 4 * v;
                double big_g = 0, count = 0, gx0 = 0, gx1 = 0, hx0 = 0, hx1 = 0, quad = 0;
                for (Py_ssize_t f = 0; f < fc; f++) {
                    const double *x = px + ((m * fc + f) * vc + v) * 2;
                    double x0 = x[0], x1 = x[1];
                    if (!(isfinite(x0) && isfinite(x1))) continue;
                    double g = 1.0;
                    if (mix[v]) {
                        double r0 = (fl[(m * vc + v) * 2] - x0) * root, r1 = (fl[(m * vc + v) * 2 + 1] - x1) * root;
                        double half_gap = 0.5 * (d4[0] * r0 * r0 + 2.0 * d4[1] * r0 * r1 + d4[3] * r1 * r1);
                        double lg = half_gap + lo[v];
                        g = 1.0 / (1.0 + exp(lg < 700.0 ? lg : 700.0));
                    }
                    double h = 1.0 - g;
                    count += 1.0;
                    big_g += g;
                    gx0 += g * x0;
                    gx1 += g * x1;
                    hx0 += h * x0;
                    hx1 += h * x1;
                    double x00 = x0 * x0, x01 = x0 * x1, x11 = x1 * x1;
                    quad += g * (c4[0] * x00 + 2.0 * c4[1] * x01 + c4[3] * x11)
                          + h * (t4[0] * x00 + 2.0 * t4[1] * x01 + t4[3] * x11);
                }
                double rest = count - big_g;
                double *a = A + (m * vc + v) * 4;
                for (int i = 0; i < 4; i++) a[i] = (big_g * c4[i] + rest * t4[i]) * w;
                B[(m * vc + v) * 2] = (c4[0] * gx0 + c4[1] * gx1 + t4[0] * hx0 + t4[1] * hx1) * w;
                B[(m * vc + v) * 2 + 1] = (c4[2] * gx0 + c4[3] * gx1 + t4[2] * hx0 + t4[3] * hx1) * w;
                Cq[m * vc + v] = quad * w;
                N[m * vc + v] = count;
            }
                ret = Py_NewRef(Py_None);
    }
    Py_buffer *all[] = {&pixels, &flat, &weights, &core, &tail, &gap, &log_odds, &mixture, &a_b, &b_b, &c_b, &n_b};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) PyBuffer_Release(all[i]);
    return ret;
}

/* A moving rig's window-frame terms J^T W J, J^T W z in place, for the core and the tail precisions:
 * WorldTrackAccumulator._slot_terms_numpy. State arrays: ring (R, K, V, 2), visible (R, K, V), jac
 * (R, K, V, 2, 3), flat (R, K, V, 2), x (R, K, 3); outputs (R, K, V, 3, 3) and (R, K, V, 3). */
static PyObject *slot_terms(PyObject *self, PyObject *args) {
    Py_buffer rows_b, slots_b, ring, visible, jac, flat, xb, root_b, core, tail, hp, bp, ht, bt;
    Py_ssize_t count, rc, kc, vc;
    if (!PyArg_ParseTuple(args, "y*y*nnnny*y*y*y*y*y*y*y*w*w*w*w*", &rows_b, &slots_b, &count, &rc, &kc, &vc, &ring,
                          &visible, &jac, &flat, &xb, &root_b, &core, &tail, &hp, &bp, &ht, &bt))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t cells = rc * kc * vc;
    if (check_len(&rows_b, count, 8, "rows") && check_len(&slots_b, count, 8, "slots")
        && check_len(&ring, cells * 2, 8, "ring") && check_len(&visible, cells, 1, "visible")
        && check_len(&jac, cells * 6, 8, "jac") && check_len(&flat, cells * 2, 8, "flat")
        && check_len(&xb, rc * kc * 3, 8, "x") && check_len(&root_b, count * vc, 8, "root")
        && check_len(&core, vc * 4, 8, "core") && check_len(&tail, vc * 4, 8, "tail")
        && check_len(&hp, cells * 9, 8, "HP") && check_len(&bp, cells * 3, 8, "bP")
        && check_len(&ht, cells * 9, 8, "HT") && check_len(&bt, cells * 3, 8, "bT")) {
        const int64_t *rows = rows_b.buf, *slots = slots_b.buf;
        int bad = 0;
        for (Py_ssize_t k = 0; k < count; k++)
            if (rows[k] < 0 || rows[k] >= rc || slots[k] < 0 || slots[k] >= kc) bad = 1;
        if (bad) {
            PyErr_SetString(PyExc_IndexError, "slot_terms: a row or slot out of range");
        } else {
            const double *rg = ring.buf, *jc = jac.buf, *fl = flat.buf, *xs = xb.buf, *rt = root_b.buf;
            const uint8_t *vis = visible.buf;
            const double *W[2] = {core.buf, tail.buf};
            double *H[2] = {hp.buf, ht.buf}, *Bv[2] = {bp.buf, bt.buf};
                        for (Py_ssize_t k = 0; k < count; k++) {
                Py_ssize_t rs = rows[k] * kc + slots[k];
                double x0 = xs[rs * 3], x1 = xs[rs * 3 + 1], x2 = xs[rs * 3 + 2];
                if (!isfinite(x0)) x0 = 0.0;
                if (!isfinite(x1)) x1 = 0.0;
                if (!isfinite(x2)) x2 = 0.0;
                for (Py_ssize_t v = 0; v < vc; v++) {
                    Py_ssize_t cell = rs * vc + v;
                    double p0 = rg[cell * 2], p1 = rg[cell * 2 + 1];
                    double j[6] = {0, 0, 0, 0, 0, 0}, z0 = 0, z1 = 0;
                    if (isfinite(p0) && isfinite(p1) && vis[cell]) {
                        double q = rt[k * vc + v];
                        memcpy(j, jc + cell * 6, sizeof(j));
                        z0 = p0 - fl[cell * 2] + (j[0] * x0 + j[1] * x1 + j[2] * x2);
                        z1 = p1 - fl[cell * 2 + 1] + (j[3] * x0 + j[4] * x1 + j[5] * x2);
                        for (int i = 0; i < 6; i++) j[i] /= q;
                        z0 /= q;
                        z1 /= q;
                    }
                    for (int which = 0; which < 2; which++) {
                        const double *w = W[which] + 4 * v;
                        double *h = H[which] + cell * 9, *b = Bv[which] + cell * 3;
                        for (int a = 0; a < 3; a++) {
                            double wj0 = w[0] * j[a] + w[1] * j[3 + a], wj1 = w[2] * j[a] + w[3] * j[3 + a];
                            b[a] = wj0 * z0 + wj1 * z1;
                            for (int c = 0; c < 3; c++) h[c * 3 + a] = j[c] * wj0 + j[3 + c] * wj1;
                        }
                    }
                }
            }
                        ret = Py_NewRef(Py_None);
        }
    }
    Py_buffer *all[] = {&rows_b, &slots_b, &ring, &visible, &jac, &flat, &xb, &root_b, &core, &tail, &hp, &bp, &ht, &bt};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) PyBuffer_Release(all[i]);
    return ret;
}

/* G^-1 sum_v J_v^T W_v d_v per landmark, G = sum_v J_v^T W_v J_v over its visible views inverted by the adjugate
 * (geometry.small_linalg.inv3), d_v its mean shift in the views seen with one (0 in the others); 0 where G is
 * singular or the step not finite: TrackAccumulator._shift_steps. */
static PyObject *shift_steps(PyObject *self, PyObject *args) {
    Py_buffer jac, precision, weights, visible, seen, mean, out;
    Py_ssize_t mc, vc;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*nnw*", &jac, &precision, &weights, &visible, &seen, &mean, &mc, &vc,
                          &out))
        return NULL;
    PyObject *ret = NULL;
    if (check_len(&jac, mc * vc * 6, 8, "jac") && check_len(&precision, vc * 4, 8, "precision")
        && check_len(&weights, mc * vc, 8, "weights") && check_len(&visible, mc * vc, 1, "visible")
        && check_len(&seen, mc * vc, 1, "seen") && check_len(&mean, mc * vc * 2, 8, "mean")
        && check_len(&out, mc * 3, 8, "out")) {
        const double *J = jac.buf, *P = precision.buf, *Wt = weights.buf, *D = mean.buf;
        const uint8_t *S = seen.buf, *Vis = visible.buf;
        double *o = out.buf;
                for (Py_ssize_t m = 0; m < mc; m++) {
            double g[9] = {0}, r[3] = {0};
            o[m * 3] = o[m * 3 + 1] = o[m * 3 + 2] = 0.0;
            for (Py_ssize_t v = 0; v < vc; v++) {
                if (!Vis[m * vc + v]) continue;  /* a visible view without shifts: d = 0, it still constrains */
                double w = Wt[m * vc + v];
                if (isnan(w)) w = 0.0;
                const double *p4 = P + 4 * v, *j = J + (m * vc + v) * 6;
                double p00 = p4[0] * w, p01 = p4[1] * w, p10 = p4[2] * w, p11 = p4[3] * w;
                int shifted = S[m * vc + v];
                double d0 = shifted ? D[(m * vc + v) * 2] : 0.0, d1 = shifted ? D[(m * vc + v) * 2 + 1] : 0.0;
                for (int c = 0; c < 3; c++) {
                    double wj0 = p00 * j[c] + p01 * j[3 + c], wj1 = p10 * j[c] + p11 * j[3 + c];
                    r[c] += wj0 * d0 + wj1 * d1;
                    for (int i = 0; i < 3; i++) g[i * 3 + c] += j[i] * wj0 + j[3 + i] * wj1;
                }
            }
            double c00 = g[4] * g[8] - g[5] * g[7], c01 = g[5] * g[6] - g[3] * g[8], c02 = g[3] * g[7] - g[4] * g[6];
            double det = g[0] * c00 + g[1] * c01 + g[2] * c02;
            if (!(fabs(det) > 0.0)) continue;
            double s0 = (c00 * r[0] + (g[2] * g[7] - g[1] * g[8]) * r[1] + (g[1] * g[5] - g[2] * g[4]) * r[2]) / det;
            double s1 = (c01 * r[0] + (g[0] * g[8] - g[2] * g[6]) * r[1] + (g[2] * g[3] - g[0] * g[5]) * r[2]) / det;
            double s2 = (c02 * r[0] + (g[1] * g[6] - g[0] * g[7]) * r[1] + (g[0] * g[4] - g[1] * g[3]) * r[2]) / det;
            if (isfinite(s0) && isfinite(s1) && isfinite(s2)) {
                o[m * 3] = s0;
                o[m * 3 + 1] = s1;
                o[m * 3 + 2] = s2;
            }
        }
                ret = Py_NewRef(Py_None);
    }
    Py_buffer *all[] = {&jac, &precision, &weights, &seen, &mean, &out};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) PyBuffer_Release(all[i]);
    return ret;
}

/* ---------------------------------------------------------------- frame check (vision.frame_check) */

/* Over every step-th row and column of image (h x w) uint8: the fractions at or below dark, at or above
 * bright, and the standard deviation (two-pass, float64). */
static PyObject *grey_statistics(PyObject *self, PyObject *args) {
    Py_buffer img;
    Py_ssize_t h, w;
    int step, dark_level, bright_level;
    if (!PyArg_ParseTuple(args, "y*nniii", &img, &h, &w, &step, &dark_level, &bright_level)) return NULL;
    PyObject *ret = NULL;
    if (step < 1) {
        PyErr_SetString(PyExc_ValueError, "step must be >= 1");
    } else if (h < 1 || w < 1) {
        PyErr_SetString(PyExc_ValueError, "an empty image");
    } else if (check_len(&img, h * w, 1, "image")) {
        const uint8_t *p = img.buf;
        double dark = 0, bright = 0, total = 0, var = 0, n;
                Py_ssize_t rows = (h + step - 1) / step, cols = (w + step - 1) / step;
        n = (double)(rows * cols);
        for (Py_ssize_t i = 0; i < h; i += step)
            for (Py_ssize_t j = 0; j < w; j += step) {
                int g = p[i * w + j];
                dark += g <= dark_level;
                bright += g >= bright_level;
                total += g;
            }
        double mean = total / n;
        for (Py_ssize_t i = 0; i < h; i += step)
            for (Py_ssize_t j = 0; j < w; j += step) {
                double d = p[i * w + j] - mean;
                var += d * d;
            }
                ret = Py_BuildValue("(ddd)", dark / n, bright / n, sqrt(var / n));
    }
    PyBuffer_Release(&img);
    return ret;
}

static PyMethodDef methods[] = {
    {"sample_patches", sample_patches, METH_VARARGS, "(image, h, w, points, n, size, out): bilinear patches."},
    {"ncc", ncc, METH_VARARGS, "(a, b, n, k, out): zero-mean NCC of patch rows."},
    {"refine_to_templates", refine_to_templates, METH_VARARGS,
     "(image, h, w, points, n, standardised, steps, textured, size, iterations, max_shift, tolerance, out, ok, "
     "similarity): inverse-compositional alignment to templates."},
    {"fit_affine", fit_affine, METH_VARARGS,
     "(anchors, residuals, base, n, affine, ridge_px2, iterations, tukey_c, min_anchors, centre, coef, weights, "
     "leverage) -> sigma: the robust affine field."},
    {"scale_at", scale_at, METH_VARARGS, "(grid, ny, nx, width, height, pixels, n, out): the shape's ratio."},
    {"mixture_stats", mixture_stats, METH_VARARGS,
     "(pixels, M, F, V, flat, weights, core, tail, gap, log_odds, mixture, A, b, c, n): the mixture form."},
    {"slot_terms", slot_terms, METH_VARARGS,
     "(rows, slots, count, R, K, V, ring, visible, jac, flat, x, root, core, tail, HP, bP, HT, bT)."},
    {"shift_steps", shift_steps, METH_VARARGS, "(jac, precision, weights, seen, mean, M, V, out): shift steps."},
    {"grey_statistics", grey_statistics, METH_VARARGS, "(image, h, w, step, dark, bright) -> fractions, std."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "native",
                                    "Compiled hot paths of wavy_triangulation (the view threads' kernels release the GIL).", -1,
                                    methods, NULL, NULL, NULL, NULL};

/* Raised with every change of a function's arguments: the Python side refuses an extension built from an
 * older source (an in-place build left behind by a pull) instead of calling it wrongly. */
#define KERNELS_ABI 2

PyMODINIT_FUNC PyInit_native(void) {
    PyObject *m = PyModule_Create(&module);
    if (m && PyModule_AddIntConstant(m, "ABI", KERNELS_ABI) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
