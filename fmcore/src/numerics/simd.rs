//! Run-time dispatch to the widest vector unit (AVX-512, AVX2, else the build's baseline) for the
//! few hot loops that profit (the nearest-neighbour screens, the orientation operators).

/// `pub(crate) fn $name($args)`: `$body` (an `#[inline(always)]` function) compiled for the widest
/// vector unit the CPU has, chosen at run time (AVX-512, AVX2, else the build's baseline). The
/// code and its floating-point operations are the same in every version (no FMA contraction),
/// so the result is too.
#[macro_export]
#[doc(hidden)]
macro_rules! widest_simd {
    ($name:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the feature (checked just above).
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use crate::widest_simd;
