//! The tools' global allocator: the system allocator, except that blocks of at least 1 MiB get a
//! mapping of their own, 2 MiB-aligned, rounded up to whole 2 MiB pages and advised as
//! transparent huge pages (`madvise(MADV_HUGEPAGE)`, Linux) before anything touches them.
//!
//! Why: the tools' large arrays (eigenbases, descriptors, file buffers: 4-10 MB each at 5k
//! vertices) are fresh memory, and every 4 KiB page of it costs a page fault on first touch. On
//! the 2-core VM we measure on, fm-descriptors (5k vertices) took 6273 faults, about a third of
//! its 23 ms. With THP in `madvise` mode (the usual default) a 2 MiB-aligned, advised block
//! faults once per 2 MiB instead. Unaligned blocks (the system allocator's, even with the glibc
//! `hugetlb=1` tunable) get huge pages only where a 2 MiB-aligned stretch happens to lie inside
//! them, and the part of a block past its last 2 MiB boundary would still fault page by page,
//! hence the rounding (at most one huge page of slack per block of 1 MiB or more). Up to 8 freed
//! mappings (64 MiB in all) are kept for reuse by blocks of the same rounded size. A fresh
//! mapping is zero-filled by the kernel, so zeroed blocks need no second pass (glibc's calloc
//! knows the same of its fresh mappings, but not of aligned ones). Where THP is off the advice
//! is a no-op; elsewhere than Linux the system allocator serves every block.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;

/// The huge page size.
const HUGE: usize = 2 << 20;
/// Blocks at least this large are huge-page aligned, rounded and advised.
const BIG: usize = 1 << 20;

pub struct HugePageAlloc;

/// Bytes mapped for a big block (None: a small block, for the system allocator).
fn big_size(l: Layout) -> Option<usize> {
    if l.size() >= BIG && l.align() <= HUGE {
        l.size().checked_next_multiple_of(HUGE)
    } else {
        None
    }
}

/// A fresh anonymous mapping of `size` bytes (a multiple of HUGE) at a HUGE-aligned address,
/// advised for huge pages; zero-filled by the kernel.
#[cfg(target_os = "linux")]
unsafe fn map_big(size: usize) -> *mut u8 {
    let span = size + HUGE;
    let p = libc::mmap(std::ptr::null_mut(), span, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_PRIVATE | libc::MAP_ANONYMOUS, -1, 0);
    if p == libc::MAP_FAILED {
        return std::ptr::null_mut();
    }
    let start = p as usize;
    let aligned = start.next_multiple_of(HUGE);
    // Unmap the slack before and after the aligned block.
    if aligned > start {
        libc::munmap(p, aligned - start);
    }
    let tail = start + span - (aligned + size);
    if tail > 0 {
        libc::munmap((aligned + size) as *mut libc::c_void, tail);
    }
    // Failure only loses the advice.
    libc::madvise(aligned as *mut libc::c_void, size, libc::MADV_HUGEPAGE);
    aligned as *mut u8
}

#[cfg(target_os = "linux")]
unsafe fn unmap_big(p: *mut u8, size: usize) {
    libc::munmap(p.cast(), size);
}

#[cfg(not(target_os = "linux"))]
unsafe fn map_big(size: usize) -> *mut u8 {
    System.alloc_zeroed(Layout::from_size_align_unchecked(size, HUGE))
}

#[cfg(not(target_os = "linux"))]
unsafe fn unmap_big(p: *mut u8, size: usize) {
    System.dealloc(p, Layout::from_size_align_unchecked(size, HUGE))
}

/// Freed big mappings kept for reuse (address, size; size 0 = empty slot): loops that allocate
/// the same large buffer at every iteration (ZoomOut, the eigensolver) would otherwise fault in
/// and zero fresh pages every time. At most CACHE_BYTES in all.
static CACHE: Mutex<[(usize, usize); CACHE_SLOTS]> = Mutex::new([(0, 0); CACHE_SLOTS]);
const CACHE_SLOTS: usize = 8;
const CACHE_BYTES: usize = 64 << 20;

fn cache() -> std::sync::MutexGuard<'static, [(usize, usize); CACHE_SLOTS]> {
    CACHE.lock().unwrap_or_else(|e| e.into_inner())
}

/// A cached mapping of exactly `size` bytes, if any.
fn take_cached(size: usize) -> Option<*mut u8> {
    let mut c = cache();
    let slot = c.iter_mut().find(|e| e.1 == size)?;
    let p = slot.0 as *mut u8;
    *slot = (0, 0);
    Some(p)
}

/// Keep a freed mapping if there is room; false if the caller must unmap it.
fn put_cached(p: *mut u8, size: usize) -> bool {
    let mut c = cache();
    let used: usize = c.iter().map(|e| e.1).sum();
    if used + size > CACHE_BYTES {
        return false;
    }
    match c.iter_mut().find(|e| e.1 == 0) {
        Some(slot) => {
            *slot = (p as usize, size);
            true
        }
        None => false,
    }
}

unsafe impl GlobalAlloc for HugePageAlloc {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        match big_size(l) {
            Some(size) => take_cached(size).unwrap_or_else(|| map_big(size)),
            None => System.alloc(l),
        }
    }

    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        match big_size(l) {
            Some(size) => match take_cached(size) {
                Some(p) => {
                    std::ptr::write_bytes(p, 0, l.size());
                    p
                }
                // Fresh mappings are zero already.
                None => map_big(size),
            },
            None => System.alloc_zeroed(l),
        }
    }

    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        match big_size(l) {
            Some(size) => {
                if !put_cached(p, size) {
                    unmap_big(p, size)
                }
            }
            None => System.dealloc(p, l),
        }
    }

    unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
        let new = Layout::from_size_align_unchecked(new_size, l.align());
        match (big_size(l), big_size(new)) {
            (None, None) => System.realloc(p, l, new_size),
            // Still within the mapped huge pages.
            (Some(old), Some(size)) if size == old => p,
            _ => {
                let q = self.alloc(new);
                if !q.is_null() {
                    std::ptr::copy_nonoverlapping(p, q, l.size().min(new_size));
                    self.dealloc(p, l);
                }
                q
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn big_blocks_are_aligned_and_keep_their_contents() {
        let a = HugePageAlloc;
        unsafe {
            for &(size, align) in &[(HUGE, 8), (3 * HUGE + 17, 64), (HUGE - 1, 8), (BIG - 1, 8), (100, 16)] {
                let l = Layout::from_size_align(size, align).unwrap();
                let p = a.alloc_zeroed(l);
                assert!(!p.is_null());
                assert_eq!(p as usize % align, 0);
                if size >= BIG {
                    assert_eq!(p as usize % HUGE, 0);
                }
                assert!((0..size).step_by(4093).all(|i| *p.add(i) == 0));
                *p.add(size - 1) = 7;
                // Grow across the threshold and back: the contents move along.
                let q = a.realloc(p, l, size * 2);
                assert_eq!(*q.add(size - 1), 7);
                let r = a.realloc(q, Layout::from_size_align(size * 2, align).unwrap(), size);
                assert_eq!(*r.add(size - 1), 7);
                a.dealloc(r, l);
            }
        }
    }
}
