/* Full condensing of the real-time iteration's QP (atlas_mpc.condensing, whose module
 * docstring states the algebra): the recursion Δw = T ΔU + t, the products
 * P = S T, off = S t with S = [J_r; A_c; E_x; E_u], the cost H = 2 R_cᵀ R_c + ρ I
 * (R_c = P's first n_r rows), q = 2 R_cᵀ (r + off_r), and the rows' bounds
 * lo = lo_const − [g_c; w_x; w_u] − off_c (hi likewise).
 *
 * Layouts. T (n_w × M, M = N n_u) and P (n_S × M) are row-major; a row's entries past
 * its prefix length (t_len, p_len: the inputs it can depend on) are structural zeros,
 * set once by the caller and never written here. H is column-major, its upper triangle
 * filled (LAPACK's dpotrf with uplo = 'U' reads it so) and its lower triangle zeroed.
 *
 * The struct is generated from atlas_mpc.ccondense.FIELDS; it is inserted below. */
#include <string.h>

/*@STRUCT@*/

static void recursion(const cond_t *c)
{
    const int nx = c->nx, nu = c->nu, M = c->N * c->nu;
    double *T = c->T, *t = c->t;
    for (int i = 0; i < nx; ++i) /* Δx_0 = lbg − g on the initial rows */
        t[c->x_start[0] + i] = c->lbg[c->init_rows[i]] - c->g[c->init_rows[i]];
    for (int k = 0; k < c->N; ++k) {
        const int x0 = c->x_start[k], x1 = c->x_start[k + 1], m = k * nu;
        for (int i = 0; i < nx; ++i) { /* c_k = g − lbg on the gap rows */
            const int row = c->dyn_rows[k * nx + i];
            t[x1 + i] = c->g[row] - c->lbg[row];
            memset(T + (size_t)(x1 + i) * M, 0, sizeof(double) * m);
        }
        /* Δx_{k+1} = A_k Δx_k + B_k Δu_k + c_k: T's rows and t, A_k by its nonzeros */
        for (int e = c->ax_ptr[k]; e < c->ax_ptr[k + 1]; ++e) {
            const double v = c->a_nz[c->ax_nz[e]];
            const double *src = T + (size_t)(x0 + c->ax_j[e]) * M;
            double *dst = T + (size_t)(x1 + c->ax_i[e]) * M;
            for (int a = 0; a < m; ++a)
                dst[a] += v * src[a];
            t[x1 + c->ax_i[e]] += v * t[x0 + c->ax_j[e]];
        }
        for (int e = c->bu_ptr[k]; e < c->bu_ptr[k + 1]; ++e)
            T[(size_t)(x1 + c->bu_i[e]) * M + m + c->bu_j[e]] = c->a_nz[c->bu_nz[e]];
    }
}

static double s_value(const cond_t *c, int src)
{
    if (src < c->n_jr)
        return c->jr_nz[src];
    if (src < c->n_jr + c->n_a)
        return c->a_nz[src - c->n_jr];
    return 1.0;
}

static void products(const cond_t *c)
{
    const int M = c->N * c->nu;
    for (int i = 0; i < c->n_S; ++i) { /* P = S T, off = S t, row by row */
        double *p = c->P + (size_t)i * M;
        const int len = c->p_len[i];
        double o = 0.0;
        memset(p, 0, sizeof(double) * len);
        for (int e = c->s_ptr[i]; e < c->s_ptr[i + 1]; ++e) {
            const int col = c->s_col[e], n = c->t_len[col];
            const double v = s_value(c, c->s_src[e]);
            const double *tr = c->T + (size_t)col * M;
            for (int a = 0; a < n; ++a)
                p[a] += v * tr[a];
            o += v * c->t[col];
        }
        c->off[i] = o;
    }
}

static void cost(const cond_t *c)
{
    const int M = c->N * c->nu;
    double *H = c->H, *q = c->q;
    memset(H, 0, sizeof(double) * M * M);
    memset(q, 0, sizeof(double) * M);
    /* H += R_gᵀ R_g over groups of four rows (h_order: by prefix length); column b of
     * the upper triangle is contiguous, so each group's update streams through it */
    for (int s = 0; s < c->n_r; s += 4) {
        const double *r[4];
        double use[4];
        int len = 0;
        for (int j = 0; j < 4; ++j) { /* a short last group repeats a row, weighted 0 */
            const int i = c->h_order[s + j < c->n_r ? s + j : s];
            r[j] = c->P + (size_t)i * M;
            use[j] = s + j < c->n_r ? 1.0 : 0.0;
            if (c->p_len[i] > len)
                len = c->p_len[i];
        }
        for (int b = 0; b < len; ++b) {
            const double f0 = use[0] * r[0][b], f1 = use[1] * r[1][b];
            const double f2 = use[2] * r[2][b], f3 = use[3] * r[3][b];
            double *h = H + (size_t)b * M;
            for (int a = 0; a <= b; ++a)
                h[a] += f0 * r[0][a] + f1 * r[1][a] + f2 * r[2][a] + f3 * r[3][a];
        }
    }
    for (int b = 0; b < M; ++b) {
        for (int a = 0; a <= b; ++a)
            H[(size_t)b * M + a] *= 2.0;
        H[(size_t)b * M + b] += c->rho;
    }
    for (int i = 0; i < c->n_r; ++i) { /* q = 2 R_cᵀ r_c */
        const double rc = 2.0 * (c->r[i] + c->off[i]);
        const double *p = c->P + (size_t)i * M;
        for (int a = 0; a < c->p_len[i]; ++a)
            q[a] += rc * p[a];
    }
}

static void bounds(const cond_t *c)
{
    for (int j = 0; j < c->n_rows; ++j) {
        const double gw =
            (j < c->n_path ? c->g[c->path_rows[j]] : c->w[c->sel[j - c->n_path]]) +
            c->off[c->n_r + j];
        c->lo[j] = c->lo_const[j] - gw;
        c->hi[j] = c->hi_const[j] - gw;
    }
}

int atlas_condense(const cond_t *c)
{
    recursion(c);
    products(c);
    cost(c);
    bounds(c);
    return 0;
}

/* y = T x and v = S_c y (S_c: S's rows past the residual's, whose products with T are
 * the rows C): C x = S_c T x through S's few nonzeros instead of C's dense rows. With
 * add_t, y = T x + t (the step Δw, v then C ΔU still). */
int atlas_rows(const cond_t *c, const double *x, double *y, double *v, int add_t)
{
    const int M = c->N * c->nu, n_w = c->n_w;
    for (int i = 0; i < n_w; ++i) {
        const double *tr = c->T + (size_t)i * M;
        double s = 0.0;
        for (int a = 0; a < c->t_len[i]; ++a)
            s += tr[a] * x[a];
        y[i] = s;
    }
    for (int i = c->n_r; i < c->n_S; ++i) {
        double s = 0.0;
        for (int e = c->s_ptr[i]; e < c->s_ptr[i + 1]; ++e)
            s += s_value(c, c->s_src[e]) * y[c->s_col[e]];
        v[i - c->n_r] = s;
    }
    if (add_t)
        for (int i = 0; i < n_w; ++i)
            y[i] += c->t[i];
    return 0;
}
