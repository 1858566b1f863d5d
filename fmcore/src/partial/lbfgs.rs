//! A small L-BFGS (Nocedal and Wright, algorithm 7.5) with a backtracking Armijo line search,
//! for the smooth non-convex energies of the partial map ([`super::cstep`], [`super::vstep`]).

/// Outcome of [`minimize`].
#[derive(Debug, Clone)]
pub struct LbfgsReport {
    pub x: Vec<f64>,
    pub f: f64,
    pub n_iter: usize,
    pub n_eval: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimise `f` from `x0`; `fg(x, g)` returns f(x) and writes the gradient. Stops after
/// `max_iter` iterations, when `max |g| <= gtol`, or when the line search fails.
pub fn minimize(mut fg: impl FnMut(&[f64], &mut [f64]) -> f64, x0: Vec<f64>, gtol: f64, max_iter: usize) -> LbfgsReport {
    const M: usize = 8;
    let n = x0.len();
    let mut x = x0;
    let mut g = vec![0.0; n];
    let mut f = fg(&x, &mut g);
    let mut n_eval = 1;
    let (mut ss, mut ys, mut rhos): (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<f64>) = (Vec::new(), Vec::new(), Vec::new());
    let (mut xn, mut gn, mut d) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut it = 0;
    while it < max_iter {
        if g.iter().fold(0.0f64, |m, v| m.max(v.abs())) <= gtol {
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
            None => 1.0 / g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300),
        };
        d.iter_mut().for_each(|d| *d *= gamma);
        for i in 0..ss.len() {
            let b = rhos[i] * dot(&ys[i], &d);
            d.iter_mut().zip(&ss[i]).for_each(|(d, s)| *d += (alpha[i] - b) * s);
        }
        d.iter_mut().for_each(|d| *d = -*d);
        let mut slope = dot(&g, &d);
        if !(slope < 0.0) {
            // Not a descent direction: restart from steepest descent.
            ss.clear();
            ys.clear();
            rhos.clear();
            let s = 1.0 / g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
            d.iter_mut().zip(&g).for_each(|(d, g)| *d = -g * s);
            slope = dot(&g, &d);
        }
        let mut t = 1.0;
        let mut fnew;
        let mut ok = false;
        for _ in 0..40 {
            xn.iter_mut().zip(&x).zip(&d).for_each(|((xn, x), d)| *xn = x + t * d);
            fnew = fg(&xn, &mut gn);
            n_eval += 1;
            if fnew.is_finite() && fnew <= f + 1e-4 * t * slope {
                ok = true;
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
        if sy > 1e-12 * dot(&y, &y).sqrt() * dot(&s, &s).sqrt() {
            if ss.len() == M {
                ss.remove(0);
                ys.remove(0);
                rhos.remove(0);
            }
            ss.push(s);
            ys.push(y);
            rhos.push(1.0 / sy);
        }
    }
    LbfgsReport { x, f, n_iter: it, n_eval }
}

#[cfg(test)]
mod tests {
    #[test]
    fn minimises_rosenbrock() {
        let r = super::minimize(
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
        assert!((r.x[0] - 1.0).abs() < 1e-5 && (r.x[1] - 1.0).abs() < 1e-5, "{:?}", r);
    }
}
