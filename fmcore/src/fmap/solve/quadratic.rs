//! The assembled quadratic `sum_t mu_t E_t(C)` of the energy terms, evaluated fast: its gradient
//! is `G = C Q1 + Q2 C + Lw o C - R - cross(C)` with the terms' pieces summed
//! ([`crate::fmap::energy::Form`]), and the cross sums of every family of operator pairs are two
//! stacked GEMMs per family. With two threads, each evaluation's cross terms are split in
//! halves, the second on a helper thread ([`CrossHelper`]).

use crate::fmap::energy::EnergyTerm;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// One family of operator pairs, stacked for the cross term, weight folded in.
pub(crate) struct Family {
    r: usize,
    symmetric: bool,
    /// [mu Y_1; ...; mu Y_r] (r k2 x k2) and [mu Y_1^T; ...] (general case).
    ys: Mat<f64>,
    yts: Mat<f64>,
    /// [X_1^T; ...; X_r^T] (r k1 x k1) and [X_1; ...; X_r].
    xts: Mat<f64>,
    xs: Mat<f64>,
}

fn vstack(ms: &[Mat<f64>], scale: f64, transpose: bool) -> Mat<f64> {
    let (k, r) = (ms.first().map_or(0, |m| m.nrows()), ms.len());
    Mat::from_fn(r * k, k, |i, j| {
        let (b, ii) = (i / k, i % k);
        scale * if transpose { ms[b][(j, ii)] } else { ms[b][(ii, j)] }
    })
}

impl Family {
    fn new(x: &[Mat<f64>], y: &[Mat<f64>], mu: f64, symmetric: bool) -> Family {
        Family {
            r: x.len(),
            symmetric,
            ys: vstack(y, mu, false),
            yts: if symmetric { Mat::zeros(0, 0) } else { vstack(y, mu, true) },
            xts: vstack(x, 1.0, true),
            xs: if symmetric { Mat::zeros(0, 0) } else { vstack(x, 1.0, false) },
        }
    }

    /// out += alpha * sum_{j in blocks} (mu Y_j) C X_j^T  (or with Y^T, X when `t`).
    fn cross_into(&self, c: MatRef<'_, f64>, out: &mut Mat<f64>, alpha: f64, t: bool, blocks: std::ops::Range<usize>, zbuf: &mut Mat<f64>, zh: &mut Mat<f64>) {
        let (k2, k1) = (c.nrows(), c.ncols());
        let (j0, nb) = (blocks.start, blocks.len());
        if nb == 0 {
            return;
        }
        let (ys, xs) = if t { (&self.yts, &self.xs) } else { (&self.ys, &self.xts) };
        // Z = Ys C: block j = mu Y_j C (k2 x k1).
        matmul(zbuf.as_mut().subrows_mut(0, nb * k2), Accum::Replace, ys.as_ref().subrows(j0 * k2, nb * k2), c, 1.0, Par::Seq);
        // Zh = [Z_1 ... Z_nb] (k2 x nb k1).
        for j in 0..nb {
            zh.as_mut().subcols_mut(j * k1, k1).copy_from(zbuf.as_ref().subrows(j * k2, k2));
        }
        matmul(out.as_mut(), Accum::Add, zh.as_ref().subcols(0, nb * k1), xs.as_ref().subrows(j0 * k1, nb * k1), alpha, Par::Seq);
    }
}

/// Per family, Z (r k2 x k1) and its horizontal restack (k2 x r k1), for [`Quadratic::cross_half`].
type CrossBufs = Vec<(Mat<f64>, Mat<f64>)>;

/// A message to the [`CrossHelper`]: C and the buffer for its half of the cross terms.
type CrossJob = (Mat<f64>, Mat<f64>);

/// The second thread of an L-BFGS run: it computes the second half of the cross terms of each
/// evaluation, polling its channel in between (yielding, so a busy machine's other work still
/// runs) instead of sleeping on it. With one thread against two, the iterations took 42.5 against
/// 27.8 ms (FAUST_r 002-007, README weights, medians of 12); the same split through `rayon::join`,
/// whose workers go to sleep between the evaluations, had shown no gain. Dropping the sender
/// ends it.
struct CrossHelper {
    to: std::sync::mpsc::Sender<CrossJob>,
    from: std::sync::mpsc::Receiver<CrossJob>,
    /// C's copy and the output buffer, while no job is out.
    idle: Option<CrossJob>,
}

/// Scratch for [`Quadratic::eval`]: the buffers of the first half of the cross terms, and of the
/// second half with its output when this thread computes that half too (no helper thread; a
/// helper holds its own).
#[derive(Default)]
pub(crate) struct EvalBufs {
    first: CrossBufs,
    second: Option<(CrossBufs, Mat<f64>)>,
    helper: Option<CrossHelper>,
}

/// The quadratic energy in C, ready for evaluation.
pub(crate) struct Quadratic {
    pub(crate) k1: usize,
    pub(crate) k2: usize,
    pub(crate) q1: Mat<f64>,
    pub(crate) q2: Mat<f64>,
    pub(crate) lw: Mat<f64>,
    pub(crate) r: Mat<f64>,
    pub(crate) c0: f64,
    pub(crate) fams: Vec<Family>,
}


impl Quadratic {
    /// Assemble `sum_t mu_t E_t` from the terms' forms: Q1, Q2, Lw = sum mu mask, R, c0 summed
    /// with their weights; each term's operator pairs become a family with its weight folded in.
    /// Terms with a zero weight are left out.
    pub(crate) fn assemble(k1: usize, k2: usize, terms: &[(f64, &dyn EnergyTerm)]) -> Quadratic {
        let mut q1 = Mat::<f64>::zeros(k1, k1);
        let mut q2 = Mat::<f64>::zeros(k2, k2);
        let mut lw = Mat::<f64>::zeros(k2, k1);
        let mut r = Mat::<f64>::zeros(k2, k1);
        let (mut c0, mut fams) = (0.0, Vec::new());
        for &(mu, t) in terms {
            if !(mu > 0.0) {
                continue;
            }
            let f = t.form();
            let add = |dst: &mut Mat<f64>, src: &Option<Mat<f64>>| {
                if let Some(m) = src {
                    *dst += Mat::from_fn(m.nrows(), m.ncols(), |i, j| mu * m[(i, j)]);
                }
            };
            add(&mut q1, &f.q1);
            add(&mut q2, &f.q2);
            add(&mut lw, &f.mask);
            add(&mut r, &f.r);
            c0 += mu * f.c0;
            if let Some(p) = &f.pairs {
                if !p.x.is_empty() {
                    fams.push(Family::new(&p.x, &p.y, mu, p.symmetric));
                }
            }
        }
        Quadratic { k1, k2, q1, q2, lw, r, c0, fams }
    }

    /// Energy and full gradient (column 0 included) at C.
    pub(crate) fn eval(&self, c: MatRef<'_, f64>, g: &mut Mat<f64>, bufs: &mut EvalBufs) -> f64 {
        let (k1, k2) = (self.k1, self.k2);
        matmul(g.as_mut(), Accum::Replace, c, self.q1.as_ref(), 1.0, Par::Seq);
        matmul(g.as_mut(), Accum::Add, self.q2.as_ref(), c, 1.0, Par::Seq);
        for j in 0..k1 {
            for i in 0..k2 {
                g[(i, j)] += self.lw[(i, j)] * c[(i, j)] - self.r[(i, j)];
            }
        }
        if bufs.first.len() != self.fams.len() {
            bufs.first = self.cross_bufs();
        }
        // The cross terms: the first half of each family's blocks into g, the second into its own
        // output, by the helper thread when there is one. The split depends only on the sizes, so the
        // sums are the same on any number of threads.
        match bufs.helper.as_mut().and_then(|h| h.idle.take().map(|job| (h, job))) {
            Some((h, (mut cc, out))) => {
                cc.copy_from(c);
                h.to.send((cc, out)).expect("the cross-term helper is alive while its sender is");
                self.cross_half(0, c, g, &mut bufs.first);
                let done = loop {
                    match h.from.try_recv() {
                        Ok(job) => break job,
                        Err(std::sync::mpsc::TryRecvError::Empty) => std::thread::yield_now(),
                        Err(e) => panic!("the cross-term helper stopped: {e}"),
                    }
                };
                *g += done.1.as_ref();
                h.idle = Some(done);
            }
            None => {
                self.cross_half(0, c, g, &mut bufs.first);
                let (half, out2) = bufs.second.get_or_insert_with(|| (self.cross_bufs(), Mat::zeros(k2, k1)));
                out2.fill(0.0);
                self.cross_half(1, c, out2, half);
                *g += out2.as_ref();
            }
        }
        // E = 1/2 <C, G - R> + c0 (quadratic: G = H C - R).
        let mut e = 0.0;
        for j in 0..k1 {
            for i in 0..k2 {
                e += c[(i, j)] * (g[(i, j)] - self.r[(i, j)]);
            }
        }
        0.5 * e + self.c0
    }

    fn cross_bufs(&self) -> CrossBufs {
        self.fams.iter().map(|f| (Mat::zeros(f.r * self.k2, self.k1), Mat::zeros(self.k2, f.r * self.k1))).collect()
    }

    /// out += half h (0: the first r/2 blocks of each family, 1: the others) of `-cross(C)`.
    fn cross_half(&self, h: usize, c: MatRef<'_, f64>, out: &mut Mat<f64>, bufs: &mut CrossBufs) {
        for (f, (zb, zh)) in self.fams.iter().zip(bufs.iter_mut()) {
            let blocks = if h == 0 { 0..f.r / 2 } else { f.r / 2..f.r };
            if f.symmetric {
                f.cross_into(c, out, -2.0, false, blocks, zb, zh);
            } else {
                f.cross_into(c, out, -1.0, false, blocks.clone(), zb, zh);
                f.cross_into(c, out, -1.0, true, blocks, zb, zh);
            }
        }
    }

    /// Multiply-adds of one evaluation's cross terms (about 2 r k1 k2 (k1 + k2) per family and
    /// direction).
    fn cross_work(&self) -> usize {
        self.fams.iter().map(|f| f.r * self.k1 * self.k2 * (self.k1 + self.k2) * if f.symmetric { 1 } else { 2 }).sum()
    }

    /// Run `body` with `bufs` given a [`CrossHelper`] on a scoped thread when there are several
    /// threads and the cross terms are worth splitting (above ~2M multiply-adds).
    pub(crate) fn with_helper<R>(&self, bufs: &mut EvalBufs, body: impl FnOnce(&mut EvalBufs) -> R) -> R {
        if crate::numerics::threads::count() < 2 || self.cross_work() < 1 << 21 {
            return body(bufs);
        }
        let (to_helper, jobs) = std::sync::mpsc::channel::<CrossJob>();
        let (results, from_helper) = std::sync::mpsc::channel::<CrossJob>();
        std::thread::scope(|scope| {
            scope.spawn(move || {
                let mut own = self.cross_bufs();
                loop {
                    match jobs.try_recv() {
                        Ok((cc, mut out)) => {
                            out.fill(0.0);
                            self.cross_half(1, cc.as_ref(), &mut out, &mut own);
                            if results.send((cc, out)).is_err() {
                                return;
                            }
                        }
                        Err(std::sync::mpsc::TryRecvError::Empty) => std::thread::yield_now(),
                        Err(std::sync::mpsc::TryRecvError::Disconnected) => return,
                    }
                }
            });
            let idle = Some((Mat::zeros(self.k2, self.k1), Mat::zeros(self.k2, self.k1)));
            bufs.helper = Some(CrossHelper { to: to_helper, from: from_helper, idle });
            let r = body(bufs);
            // Dropping the sender stops the helper; the scope then joins it.
            bufs.helper = None;
            r
        })
    }
}
