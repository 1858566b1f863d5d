//! L-BFGS (Nocedal and Wright, algorithm 7.5: two-loop recursion, memory m) with a backtracking
//! Armijo line search (c1 = 1e-4, at most 40 halvings), for the smooth unconstrained energies of
//! the partial map (`partial`) and of the flow fit (`fmap::flow`).
//!
//! `fg(x, g)` returns f(x) and writes the gradient into g; a non-finite value (an overflow, a
//! point outside the energy's domain) rejects the trial step, which is then halved. The
//! iteration stops when `done` says so (it sees the energy, the gradient and the last decrease),
//! after `max_iter` iterations, or when the line search finds no decrease. A direction that is
//! not a descent direction restarts from steepest descent with the history cleared.

/// Outcome of [`minimize`].
#[derive(Debug, Clone)]
pub struct LbfgsReport {
    pub x: Vec<f64>,
    pub f: f64,
    /// f at x0.
    pub f0: f64,
    pub n_iter: usize,
    /// Evaluations of fg, line-search trials included.
    pub n_eval: usize,
    /// Whether `done` stopped the iteration (not the iteration limit or a failed line search).
    pub converged: bool,
}

/// What the stopping rule of [`minimize`] sees before each iteration.
pub struct State<'a> {
    pub iter: usize,
    pub f: f64,
    pub f0: f64,
    pub g: &'a [f64],
    /// |g| at x0 (Euclidean).
    pub g0_norm: f64,
    /// f before the last step minus f after it (infinite before the first step).
    pub decrease: f64,
}

/// Iteration limit and memory of [`minimize`].
#[derive(Debug, Clone, Copy)]
pub struct Options {
    pub max_iter: usize,
    pub memory: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Euclidean norm.
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Minimise `fg` from `x0` (module docs).
pub fn minimize(
    mut fg: impl FnMut(&[f64], &mut [f64]) -> f64,
    x0: Vec<f64>,
    opts: Options,
    mut done: impl FnMut(&State) -> bool,
) -> LbfgsReport {
    let n = x0.len();
    let mut x = x0;
    let mut g = vec![0.0; n];
    let mut f = fg(&x, &mut g);
    let f0 = f;
    let g0_norm = norm(&g);
    let mut n_eval = 1;
    let (mut ss, mut ys, mut rhos): (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<f64>) = (Vec::new(), Vec::new(), Vec::new());
    let (mut xn, mut gn, mut d) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut it, mut decrease, mut converged) = (0, f64::INFINITY, false);
    while it < opts.max_iter {
        if done(&State { iter: it, f, f0, g: &g, g0_norm, decrease }) {
            converged = true;
            break;
        }
        // Two-loop recursion: d = -H g.
        d.copy_from_slice(&g);
        let mut alpha = vec![0.0; ss.len()];
        for i in (0..ss.len()).rev() {
            alpha[i] = rhos[i] * dot(&ss[i], &d);
            d.iter_mut().zip(&ys[i]).for_each(|(d, y)| *d -= alpha[i] * y);
        }
        let gamma = match ss.last() {
            Some(s) => dot(s, ys.last().unwrap()) / dot(ys.last().unwrap(), ys.last().unwrap()),
            None => 1.0 / norm(&g).max(1e-300),
        };
        d.iter_mut().for_each(|d| *d *= gamma);
        for i in 0..ss.len() {
            let b = rhos[i] * dot(&ys[i], &d);
            d.iter_mut().zip(&ss[i]).for_each(|(d, s)| *d += (alpha[i] - b) * s);
        }
        d.iter_mut().for_each(|d| *d = -*d);
        let mut slope = dot(&g, &d);
        if !(slope < 0.0) {
            ss.clear();
            ys.clear();
            rhos.clear();
            let s = 1.0 / norm(&g).max(1e-300);
            d.iter_mut().zip(&g).for_each(|(d, g)| *d = -g * s);
            slope = dot(&g, &d);
        }
        let mut t = 1.0;
        let mut ok = false;
        for _ in 0..40 {
            xn.iter_mut().zip(&x).zip(&d).for_each(|((xn, x), d)| *xn = x + t * d);
            let fnew = fg(&xn, &mut gn);
            n_eval += 1;
            if fnew.is_finite() && fnew <= f + 1e-4 * t * slope {
                ok = true;
                decrease = f - fnew;
                f = fnew;
                break;
            }
            t *= 0.5;
        }
        it += 1;
        if !ok {
            break;
        }
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        std::mem::swap(&mut x, &mut xn);
        std::mem::swap(&mut g, &mut gn);
        if sy > 1e-12 * norm(&y) * norm(&s) {
            if ss.len() == opts.memory.max(1) {
                ss.remove(0);
                ys.remove(0);
                rhos.remove(0);
            }
            ss.push(s);
            ys.push(y);
            rhos.push(1.0 / sy);
        }
    }
    if !converged && it == opts.max_iter {
        converged = done(&State { iter: it, f, f0, g: &g, g0_norm, decrease });
    }
    LbfgsReport { x, f, f0, n_iter: it, n_eval, converged }
}

/// [`minimize`] until `max |g| <= gtol`, memory 8.
pub fn minimize_gtol(fg: impl FnMut(&[f64], &mut [f64]) -> f64, x0: Vec<f64>, gtol: f64, max_iter: usize) -> LbfgsReport {
    minimize(fg, x0, Options { max_iter, memory: 8 }, |s| s.g.iter().fold(0.0f64, |m, v| m.max(v.abs())) <= gtol)
}

#[cfg(test)]
mod tests {
    #[test]
    fn minimises_rosenbrock() {
        let r = super::minimize_gtol(
            |x, g| {
                let (a, b) = (x[0], x[1]);
                g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
                g[1] = 200.0 * (b - a * a);
                (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
            },
            vec![-1.2, 1.0],
            1e-8,
            500,
        );
        assert!((r.x[0] - 1.0).abs() < 1e-5 && (r.x[1] - 1.0).abs() < 1e-5 && r.converged, "{:?}", r);
    }

    #[test]
    fn a_non_finite_trial_is_a_rejected_step() {
        // f = x^2 for x < 3, infinite beyond: from x0 = 2.5 the first full step overshoots.
        let r = super::minimize_gtol(|x, g| if x[0] < 3.0 { g[0] = 2.0 * x[0]; x[0] * x[0] } else { f64::INFINITY }, vec![2.5], 1e-10, 50);
        assert!(r.x[0].abs() < 1e-8 && r.converged, "{r:?}");
    }
}
