//! Colour maps for scalar functions on a shape: `viridis` (perceptually uniform, matplotlib's
//! default) and `coolwarm` (diverging, Moreland 2009), as piecewise-linear tables sampled from
//! matplotlib at evenly spaced points; values in [0, 1] (clamped) to RGB in [0, 1].

/// A named colour map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Colormap {
    Viridis,
    Coolwarm,
}

/// viridis at t = 0, 1/8, ..., 1 (matplotlib).
const VIRIDIS: [[f32; 3]; 9] = [
    [0.267, 0.005, 0.329],
    [0.283, 0.141, 0.458],
    [0.254, 0.265, 0.530],
    [0.207, 0.372, 0.553],
    [0.164, 0.471, 0.558],
    [0.128, 0.567, 0.551],
    [0.135, 0.659, 0.518],
    [0.267, 0.749, 0.441],
    [0.993, 0.906, 0.144],
];

/// coolwarm at t = 0, 1/8, ..., 1 (matplotlib).
const COOLWARM: [[f32; 3]; 9] = [
    [0.230, 0.299, 0.754],
    [0.353, 0.472, 0.887],
    [0.486, 0.623, 0.970],
    [0.619, 0.741, 0.998],
    [0.865, 0.865, 0.865],
    [0.958, 0.733, 0.616],
    [0.958, 0.603, 0.482],
    [0.887, 0.408, 0.322],
    [0.706, 0.016, 0.150],
];

impl Colormap {
    /// The colour of `t` (clamped to [0, 1]; NaN gives the lowest colour).
    pub fn at(self, t: f64) -> [f32; 3] {
        let table: &[[f32; 3]] = match self {
            Colormap::Viridis => &VIRIDIS,
            Colormap::Coolwarm => &COOLWARM,
        };
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } as f32;
        let x = t * (table.len() - 1) as f32;
        let i = (x.floor() as usize).min(table.len() - 2);
        let f = x - i as f32;
        let (a, b) = (table[i], table[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
    }

    /// Per-vertex colours of `f`, scaled linearly from `range` (default: the min and max of the
    /// finite values; a constant function maps to the middle colour).
    pub fn colors(self, f: &[f64], range: Option<(f64, f64)>) -> Vec<[f32; 3]> {
        let (lo, hi) = range.unwrap_or_else(|| {
            f.iter().filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)))
        });
        let d = hi - lo;
        f.iter().map(|&v| self.at(if d > 0.0 && d.is_finite() { (v - lo) / d } else { 0.5 })).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_and_clamping() {
        assert_eq!(Colormap::Viridis.at(0.0), VIRIDIS[0]);
        let top = Colormap::Viridis.at(1.0);
        assert!((0..3).all(|a| (top[a] - VIRIDIS[8][a]).abs() < 1e-6), "{top:?}");
        assert_eq!(Colormap::Coolwarm.at(-3.0), COOLWARM[0]);
        assert_eq!(Colormap::Coolwarm.at(0.5), COOLWARM[4]);
        let c = Colormap::Viridis.colors(&[2.0, 2.0], None);
        assert_eq!(c[0], Colormap::Viridis.at(0.5));
    }
}
