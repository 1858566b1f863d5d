//! Reused buffers: the large arrays a refinement loop fills anew at every iteration (ZoomOut's
//! transported embedding, the cluster search's data table, the pulled-back basis) are taken from
//! and given back to a small per-thread pool, so that the loop does not zero (or first-touch)
//! megabytes per iteration. A taken buffer holds stale values: the caller overwrites all of it.

use std::cell::RefCell;

/// Buffers kept per thread and element type (the few a loop uses at once).
const KEEP: usize = 4;

pub trait Pooled: Copy + Default + 'static {
    fn with_pool<R>(f: impl FnOnce(&mut Vec<Vec<Self>>) -> R) -> R;
}

macro_rules! pooled {
    ($t:ty, $name:ident) => {
        thread_local! { static $name: RefCell<Vec<Vec<$t>>> = const { RefCell::new(Vec::new()) }; }
        impl Pooled for $t {
            fn with_pool<R>(f: impl FnOnce(&mut Vec<Vec<$t>>) -> R) -> R {
                $name.with(|p| f(&mut p.borrow_mut()))
            }
        }
    };
}
pooled!(f64, POOL_F64);
pooled!(f32, POOL_F32);

/// A buffer of `len` elements with unspecified (stale or default) contents: the pooled buffer of
/// the largest capacity, resized (only growth is written), or a new one.
pub fn take<T: Pooled>(len: usize) -> Vec<T> {
    let mut v = T::with_pool(|p| {
        let best = (0..p.len()).max_by_key(|&i| p[i].capacity());
        best.map(|i| p.swap_remove(i)).unwrap_or_default()
    });
    if v.len() >= len {
        v.truncate(len);
    } else {
        v.resize(len, T::default());
    }
    v
}

/// Give a buffer back to this thread's pool (dropped when the pool is full).
pub fn give<T: Pooled>(v: Vec<T>) {
    T::with_pool(|p| {
        if p.len() < KEEP {
            p.push(v);
        }
    });
}

/// Put buffers of these lengths (allocated and written, so their pages are in) into this
/// thread's pool now, for a loop that will take them later: its first iteration then finds them
/// ready instead of faulting megabytes in, and buffers that grow per iteration never move.
pub fn prefill<T: Pooled>(lens: &[usize]) {
    let bufs: Vec<Vec<T>> = lens.iter().map(|&len| take(len)).collect();
    bufs.into_iter().for_each(give);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_buffer_is_taken_again_without_a_new_allocation() {
        let v: Vec<f64> = take(1000);
        assert_eq!(v.len(), 1000);
        let ptr = v.as_ptr();
        give(v);
        // Smaller and slightly larger requests reuse the same block (grown in place or not).
        let w: Vec<f64> = take(600);
        assert_eq!((w.len(), w.as_ptr()), (600, ptr));
        give(w);
        let x: Vec<f64> = take(1000);
        assert_eq!((x.len(), x.as_ptr()), (1000, ptr));
        // Another type has its own pool; a thread's pool is its own.
        let y: Vec<f32> = take(5);
        assert_eq!(y, vec![0.0f32; 5]);
        std::thread::spawn(|| assert_eq!(take::<f64>(3), vec![0.0; 3])).join().unwrap();
        give(x);
        for _ in 0..2 * KEEP {
            give(vec![1.0f64; 10]);
        }
        assert_eq!(f64::with_pool(|p| p.len()), KEEP);
    }

    #[test]
    fn prefilled_buffers_are_the_ones_taken_later() {
        std::thread::spawn(|| {
            prefill::<f64>(&[5000]);
            let ptr = f64::with_pool(|p| p[0].as_ptr());
            // Smaller requests, as a growing loop makes them, take the same block.
            for len in [1000, 3000, 5000] {
                let v: Vec<f64> = take(len);
                assert_eq!((v.len(), v.as_ptr()), (len, ptr));
                give(v);
            }
        })
        .join()
        .unwrap();
    }

}
