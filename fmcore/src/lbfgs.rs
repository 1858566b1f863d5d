//! Limited-memory BFGS (Nocedal & Wright, "Numerical Optimization", 2nd ed., Alg. 7.4 two-loop
//! recursion and Alg. 7.5), written here rather than taken from a crate: the functional map
//! energy needs only ~150 lines, an optional preconditioner (the initial inverse Hessian
//! `H0 = gamma P^-1`, P given as a closure) and an exact line search for quadratic objectives, which the
//! general-purpose crates (argmin, liblbfgs ports) do not offer; it also keeps the dependency
//! tree small.
//!
//! Stopping tests follow SciPy's L-BFGS-B (`fmin_l_bfgs_b`): `max_i |g_i| <= pgtol`, or a relative
//! decrease `(f_k - f_{k+1}) / max(|f_k|, |f_{k+1}|, 1) <= factr * eps`.
//!
//! Line searches:
//! * [`LineSearch::Wolfe`]: bracketing/zoom search for the strong Wolfe conditions (N&W Alg. 3.5,
//!   3.6) with c1 = 1e-4, c2 = 0.9 and cubic interpolation; for any smooth objective.
//! * [`LineSearch::ExactQuadratic`]: only for an exactly quadratic objective
//!   `f(x) = x'Hx/2 - b'x + c` (H positive semi-definite). One evaluation at `x + d` gives the
//!   curvature `q = (g(x+d) - g(x))'d`; the minimiser along d is `t = -g'd / q`, and by linearity
//!   `g(x + t d) = g + t (g(x+d) - g)`, `f(x + t d) = f + t g'd + t^2 q / 2`: one evaluation per
//!   iteration. With exact line searches L-BFGS on a quadratic generates the (preconditioned)
//!   conjugate gradient iterates (Nocedal & Wright, section 7.2 and Thm 5.3). The true gradient is
//!   re-evaluated every `refresh` iterations and before accepting convergence.

/// Which line search to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineSearch {
    Wolfe,
    ExactQuadratic,
}

#[derive(Debug, Clone)]
pub struct Options {
    /// Number of stored correction pairs (SciPy's default 10).
    pub m: usize,
    /// Stop when the max-norm of the gradient is at most this.
    pub pgtol: f64,
    /// Stop when the relative decrease is at most `factr * f64::EPSILON` (0 disables).
    pub factr: f64,
    pub max_iter: usize,
    pub max_eval: usize,
    pub line_search: LineSearch,
    /// ExactQuadratic only: recompute the true gradient every this many iterations.
    pub refresh: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            m: 10,
            pgtol: 1e-5,
            factr: 1e7,
            max_iter: 15000,
            max_eval: 15000,
            line_search: LineSearch::Wolfe,
            refresh: 50,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Report {
    pub x: Vec<f64>,
    pub f: f64,
    pub n_iter: usize,
    pub n_eval: usize,
    pub converged: bool,
    pub message: &'static str,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// A preconditioner: `apply(r, out)` writes `P^-1 r` for a symmetric positive definite P
/// approximating the Hessian (the initial inverse Hessian is `gamma P^-1`).
pub type Precond<'a> = &'a dyn Fn(&[f64], &mut [f64]);

/// Diagonal preconditioner `P = Diag(d)` (entries <= 0 treated as 1).
pub fn diagonal(d: &[f64]) -> impl Fn(&[f64], &mut [f64]) + '_ {
    move |r: &[f64], out: &mut [f64]| {
        for i in 0..r.len() {
            out[i] = if d[i] > 0.0 { r[i] / d[i] } else { r[i] };
        }
    }
}

/// Minimise `f`, given as `fg(x, grad) -> f(x)` (writes the gradient), from `x0`.
pub fn minimize<F>(mut fg: F, x0: Vec<f64>, precond: Option<Precond<'_>>, opts: &Options) -> Report
where
    F: FnMut(&[f64], &mut [f64]) -> f64,
{
    let n = x0.len();
    let mut x = x0;
    let mut g = vec![0.0; n];
    let mut f = fg(&x, &mut g);
    let mut n_eval = 1;
    let mut pbuf = vec![0.0; n];
    let mut s_hist: Vec<Vec<f64>> = Vec::new();
    let mut y_hist: Vec<Vec<f64>> = Vec::new();
    let mut rho: Vec<f64> = Vec::new();
    let mut gamma = 1.0;
    let mut d = vec![0.0; n];
    let mut alpha = vec![0.0; opts.m];
    let mut xt = vec![0.0; n];
    let mut gt = vec![0.0; n];
    let mut since_refresh = 0;
    for it in 0..opts.max_iter {
        if !f.is_finite() {
            return Report { x, f, n_iter: it, n_eval, converged: false, message: "non-finite objective" };
        }
        if max_abs(&g) <= opts.pgtol {
            if opts.line_search == LineSearch::ExactQuadratic && since_refresh > 0 {
                // Confirm on the true gradient.
                f = fg(&x, &mut g);
                n_eval += 1;
                since_refresh = 0;
                if max_abs(&g) > opts.pgtol {
                    continue;
                }
            }
            return Report { x, f, n_iter: it, n_eval, converged: true, message: "projected gradient <= pgtol" };
        }
        if n_eval >= opts.max_eval {
            return Report { x, f, n_iter: it, n_eval, converged: false, message: "too many evaluations" };
        }
        // Two-loop recursion: d = -H g.
        for (v, gi) in d.iter_mut().zip(&g) {
            *v = -gi;
        }
        let h = s_hist.len();
        for i in (0..h).rev() {
            let a = rho[i] * dot(&s_hist[i], &d);
            alpha[i] = a;
            for (v, yi) in d.iter_mut().zip(&y_hist[i]) {
                *v -= a * yi;
            }
        }
        match precond {
            Some(p) => {
                p(&d, &mut pbuf);
                d.iter_mut().zip(&pbuf).for_each(|(v, w)| *v = gamma * w);
            }
            None => d.iter_mut().for_each(|v| *v *= gamma),
        }
        for i in 0..h {
            let b = rho[i] * dot(&y_hist[i], &d);
            for (v, si) in d.iter_mut().zip(&s_hist[i]) {
                *v += (alpha[i] - b) * si;
            }
        }
        let mut gd = dot(&g, &d);
        if !(gd < 0.0) {
            // Not a descent direction (numerical trouble): restart from steepest descent.
            s_hist.clear();
            y_hist.clear();
            rho.clear();
            for (v, gi) in d.iter_mut().zip(&g) {
                *v = -gi;
            }
            gd = dot(&g, &d);
            if !(gd < 0.0) {
                return Report { x, f, n_iter: it, n_eval, converged: true, message: "zero gradient" };
            }
        }
        // Initial trial step: 1, except on the first iteration (1 / |g| as SciPy).
        let t0 = if h == 0 && it == 0 { (1.0 / dot(&g, &g).sqrt()).min(1.0) } else { 1.0 };
        let (t, f_new) = match opts.line_search {
            LineSearch::ExactQuadratic => {
                for i in 0..n {
                    xt[i] = x[i] + t0 * d[i];
                }
                let ft = fg(&xt, &mut gt);
                n_eval += 1;
                since_refresh += 1;
                // Curvature along t0 d.
                let q: f64 = (0..n).map(|i| (gt[i] - g[i]) * d[i]).sum::<f64>() / t0;
                let t = if q > 0.0 { -gd / q } else { t0 };
                if q > 0.0 {
                    let r = t / t0;
                    for i in 0..n {
                        gt[i] = g[i] + r * (gt[i] - g[i]);
                    }
                    (t, f + t * gd + 0.5 * t * t * q)
                } else {
                    (t0, ft)
                }
            }
            LineSearch::Wolfe => match wolfe(&mut fg, &x, f, &g, &d, gd, t0, &mut xt, &mut gt, &mut n_eval) {
                Some(v) => v,
                None => {
                    return Report { x, f, n_iter: it, n_eval, converged: false, message: "line search failed" };
                }
            },
        };
        // s = t d, y = g_new - g; update x, g, f.
        let mut s = vec![0.0; n];
        let mut y = vec![0.0; n];
        for i in 0..n {
            s[i] = t * d[i];
            x[i] += s[i];
            y[i] = gt[i] - g[i];
            g[i] = gt[i];
        }
        if opts.line_search == LineSearch::ExactQuadratic && since_refresh >= opts.refresh {
            let fr = fg(&x, &mut g);
            n_eval += 1;
            since_refresh = 0;
            let f_old = f;
            f = fr;
            let _ = f_old;
        } else {
            let f_old = f;
            f = f_new;
            if opts.factr > 0.0 && (f_old - f) / f_old.abs().max(f.abs()).max(1.0) <= opts.factr * f64::EPSILON {
                return Report { x, f, n_iter: it + 1, n_eval, converged: true, message: "relative reduction <= factr*eps" };
            }
        }
        let sy = dot(&s, &y);
        if sy > 1e-300 {
            let yhy = match precond {
                Some(p) => {
                    p(&y, &mut pbuf);
                    dot(&y, &pbuf)
                }
                None => dot(&y, &y),
            };
            gamma = sy / yhy;
            if s_hist.len() == opts.m {
                s_hist.remove(0);
                y_hist.remove(0);
                rho.remove(0);
            }
            s_hist.push(s);
            y_hist.push(y);
            rho.push(1.0 / sy);
        }
    }
    Report { x, f, n_iter: opts.max_iter, n_eval, converged: false, message: "too many iterations" }
}

/// Strong Wolfe line search (N&W Alg. 3.5 + zoom 3.6). Returns (step, f); `gt` holds the gradient.
#[allow(clippy::too_many_arguments)]
fn wolfe<F>(
    fg: &mut F,
    x: &[f64],
    f0: f64,
    _g0: &[f64],
    d: &[f64],
    gd0: f64,
    t_init: f64,
    xt: &mut [f64],
    gt: &mut [f64],
    n_eval: &mut usize,
) -> Option<(f64, f64)>
where
    F: FnMut(&[f64], &mut [f64]) -> f64,
{
    let (c1, c2) = (1e-4, 0.9);
    let mut eval = |t: f64, xt: &mut [f64], gt: &mut [f64], n_eval: &mut usize| -> (f64, f64) {
        for i in 0..x.len() {
            xt[i] = x[i] + t * d[i];
        }
        let f = fg(xt, gt);
        *n_eval += 1;
        (f, dot(gt, d))
    };
    let (mut t_prev, mut f_prev, mut gd_prev) = (0.0, f0, gd0);
    let mut t = t_init;
    for i in 0..30 {
        let (ft, gdt) = eval(t, xt, gt, n_eval);
        if !ft.is_finite() || ft > f0 + c1 * t * gd0 || (i > 0 && ft >= f_prev) {
            return zoom(&mut eval, t_prev, f_prev, gd_prev, t, ft, gdt, f0, gd0, c1, c2, xt, gt, n_eval);
        }
        if gdt.abs() <= -c2 * gd0 {
            return Some((t, ft));
        }
        if gdt >= 0.0 {
            return zoom(&mut eval, t, ft, gdt, t_prev, f_prev, gd_prev, f0, gd0, c1, c2, xt, gt, n_eval);
        }
        t_prev = t;
        f_prev = ft;
        gd_prev = gdt;
        t *= 2.0;
    }
    None
}

/// Minimiser of the cubic interpolating f and f' at a and b, kept inside the interval.
fn cubic_min(a: f64, fa: f64, ga: f64, b: f64, fb: f64, gb: f64) -> f64 {
    let d1 = ga + gb - 3.0 * (fa - fb) / (a - b);
    let disc = d1 * d1 - ga * gb;
    let (lo, hi) = (a.min(b), a.max(b));
    if disc >= 0.0 {
        let d2 = disc.sqrt() * (b - a).signum();
        let t = b - (b - a) * (gb + d2 - d1) / (gb - ga + 2.0 * d2);
        if t.is_finite() && t > lo + 0.1 * (hi - lo) && t < hi - 0.1 * (hi - lo) {
            return t;
        }
    }
    0.5 * (a + b)
}

#[allow(clippy::too_many_arguments)]
fn zoom<E>(
    eval: &mut E,
    mut lo: f64,
    mut f_lo: f64,
    mut gd_lo: f64,
    mut hi: f64,
    mut f_hi: f64,
    mut gd_hi: f64,
    f0: f64,
    gd0: f64,
    c1: f64,
    c2: f64,
    xt: &mut [f64],
    gt: &mut [f64],
    n_eval: &mut usize,
) -> Option<(f64, f64)>
where
    E: FnMut(f64, &mut [f64], &mut [f64], &mut usize) -> (f64, f64),
{
    for _ in 0..40 {
        let t = if f_hi.is_finite() { cubic_min(lo, f_lo, gd_lo, hi, f_hi, gd_hi) } else { 0.5 * (lo + hi) };
        let (ft, gdt) = eval(t, xt, gt, n_eval);
        if !ft.is_finite() || ft > f0 + c1 * t * gd0 || ft >= f_lo {
            hi = t;
            f_hi = ft;
            gd_hi = gdt;
        } else {
            if gdt.abs() <= -c2 * gd0 {
                return Some((t, ft));
            }
            if gdt * (hi - lo) >= 0.0 {
                hi = lo;
                f_hi = f_lo;
                gd_hi = gd_lo;
            }
            lo = t;
            f_lo = ft;
            gd_lo = gdt;
        }
        if (hi - lo).abs() < 1e-16 * lo.abs().max(1e-300) {
            break;
        }
    }
    // Accept the best point found if it decreased f.
    if lo > 0.0 && f_lo < f0 {
        let (ft, _) = eval(lo, xt, gt, n_eval);
        return Some((lo, ft));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rosenbrock(x: &[f64], g: &mut [f64]) -> f64 {
        let n = x.len();
        let mut f = 0.0;
        g.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n - 1 {
            let a = x[i + 1] - x[i] * x[i];
            let b = 1.0 - x[i];
            f += 100.0 * a * a + b * b;
            g[i] += -400.0 * x[i] * a - 2.0 * b;
            g[i + 1] += 200.0 * a;
        }
        f
    }

    #[test]
    fn rosenbrock_wolfe() {
        let opts = Options { pgtol: 1e-8, factr: 0.0, ..Default::default() };
        let r = minimize(rosenbrock, vec![-1.2, 1.0, -1.2, 1.0, 0.5], None, &opts);
        assert!(r.converged, "{}", r.message);
        for v in &r.x {
            assert!((v - 1.0).abs() < 1e-6, "{:?}", r.x);
        }
    }

    /// f = x'Hx/2 - b'x with an ill-conditioned diagonal-plus-coupling H: exact line search and
    /// Wolfe both reach the solution of H x = b; with the Jacobi preconditioner in fewer steps.
    #[test]
    fn quadratic_exact_line_search() {
        let n = 60;
        let h = |i: usize, j: usize| -> f64 {
            let d = if i == j { 1.0 + (i * i) as f64 } else { 0.0 };
            d + if (i as i64 - j as i64).abs() == 1 { 0.3 } else { 0.0 }
        };
        let b: Vec<f64> = (0..n).map(|i| ((i * 7) % 5) as f64 - 2.0).collect();
        let fg = |x: &[f64], g: &mut [f64]| -> f64 {
            let mut f = 0.0;
            for i in 0..n {
                let hx: f64 = (0..n).map(|j| h(i, j) * x[j]).sum();
                g[i] = hx - b[i];
                f += 0.5 * x[i] * hx - b[i] * x[i];
            }
            f
        };
        let base = Options { pgtol: 1e-10, factr: 0.0, ..Default::default() };
        let exact = Options { line_search: LineSearch::ExactQuadratic, ..base.clone() };
        let r1 = minimize(fg, vec![0.0; n], None, &exact);
        let r2 = minimize(fg, vec![0.0; n], None, &Options { pgtol: 1e-5, ..base.clone() });
        let diag: Vec<f64> = (0..n).map(|i| h(i, i)).collect();
        let pre = diagonal(&diag);
        let r3 = minimize(fg, vec![0.0; n], Some(&pre), &exact);
        for r in [&r1, &r2, &r3] {
            assert!(r.converged, "{}", r.message);
            let mut g = vec![0.0; n];
            fg(&r.x, &mut g);
            assert!(max_abs(&g) <= 1e-5);
        }
        assert!(r3.n_eval < r1.n_eval, "{} vs {}", r3.n_eval, r1.n_eval);
        assert!(r1.f <= r2.f + 1e-14 * r1.f.abs() && (r1.f - r2.f).abs() < 1e-9 * r1.f.abs());
    }
}
