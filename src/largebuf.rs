//! [`LargeBuf`]: an owned buffer (of `f32`, or `i16` for the fast path's packed bank) for
//! large tables read at random rows (the trajectory bank), backed by 2 MiB pages where the
//! system gives them.
//!
//! # Why not a `Vec<f32>`
//!
//! CU-MPPI reads 2 500 random 320-byte rows of a 100 000-trajectory bank (32 MB) every tick.
//! With 4 KiB pages that bank spans 7 800 pages, far more than the data TLB holds, so nearly
//! every row costs a page walk on top of its cache misses. Linux backs an anonymous region
//! with transparent huge pages (`madvise` mode, the common default) only if the region is
//! 2 MiB-aligned and advised with `MADV_HUGEPAGE` *before* its pages are first touched; a
//! `Vec` guarantees neither, and no maintained crate offers just this (huge-page crates
//! allocate hugetlbfs pages that need root set-up, or are whole allocators). So buffers of
//! 2 MiB or more are allocated here with 2 MiB alignment, advised, and then zero-filled.
//! Where the advice is refused (other systems, THP off) the buffer is an ordinary aligned
//! allocation, so results never depend on it.

use std::alloc::{alloc, dealloc, handle_alloc_error, Layout};
use std::ops::{Deref, DerefMut};
use std::ptr::NonNull;

/// Size and alignment of a huge page (x86-64 and most aarch64 Linux kernels).
pub const HUGE_PAGE: usize = 2 << 20;

/// Element types a [`LargeBuf`] may hold: plain numbers whose all-zero bit pattern is 0, so a
/// zero-filled allocation is initialised.
pub trait ZeroBits: Copy + PartialEq + std::fmt::Debug + Send + Sync + private::Sealed {}
impl ZeroBits for f32 {}
impl ZeroBits for i16 {}

mod private {
    /// Only this module's types are [`super::ZeroBits`].
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for i16 {}
}

/// An owned, zero-initialised buffer of fixed length (see the module docs).
pub struct LargeBuf<T: ZeroBits = f32> {
    ptr: NonNull<T>,
    len: usize,
    layout: Layout,
}

// SAFETY: LargeBuf owns its allocation exclusively, like a Vec<T> (T: Send + Sync).
unsafe impl<T: ZeroBits> Send for LargeBuf<T> {}
// SAFETY: shared references only read it, like a &[T].
unsafe impl<T: ZeroBits> Sync for LargeBuf<T> {}

impl<T: ZeroBits> LargeBuf<T> {
    /// A buffer of `len` zeros: huge-page backed where possible when it spans at least one
    /// huge page.
    ///
    /// # Panics
    /// If the size in bytes overflows `isize` (callers bound every size they read first);
    /// aborts like `Vec` when the allocation fails.
    pub fn zeroed(len: usize) -> Self {
        let bytes = len
            .checked_mul(std::mem::size_of::<T>())
            .expect("LargeBuf size overflows");
        let align = if bytes >= HUGE_PAGE {
            HUGE_PAGE
        } else {
            std::mem::align_of::<T>()
        };
        // Round up to whole pages so the advice covers the tail too.
        let size = bytes.div_ceil(align).max(1) * align;
        let layout = Layout::from_size_align(size, align).expect("LargeBuf layout");
        // SAFETY: the layout has a non-zero size.
        let raw = unsafe { alloc(layout) };
        let Some(bytes_ptr) = NonNull::new(raw) else {
            handle_alloc_error(layout)
        };
        if align == HUGE_PAGE {
            advise_huge(raw, size);
        }
        // SAFETY: `raw` points to `size >= bytes` writable bytes; all-zero bits are a valid
        // zero of every `ZeroBits` type.
        unsafe { std::ptr::write_bytes(raw, 0, size) };
        Self {
            ptr: bytes_ptr.cast(),
            len,
            layout,
        }
    }

    /// A buffer holding a copy of `data`.
    pub fn from_slice(data: &[T]) -> Self {
        let mut b = Self::zeroed(data.len());
        b.copy_from_slice(data);
        b
    }

    /// Whether this buffer's allocation is 2 MiB-aligned (it was advised for huge pages;
    /// whether the kernel gave them is its choice).
    pub fn is_huge_aligned(&self) -> bool {
        self.layout.align() == HUGE_PAGE
    }
}

/// Ask the kernel for transparent huge pages over `[ptr, ptr + size)` (Linux only; a refusal
/// is harmless).
fn advise_huge(ptr: *mut u8, size: usize) {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: the range is one live allocation of ours; madvise only changes how the
        // kernel backs it (or fails with an error code, which is ignored: the pages are
        // then ordinary ones).
        unsafe {
            libc::madvise(ptr.cast(), size, libc::MADV_HUGEPAGE);
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (ptr, size);
    }
}

impl<T: ZeroBits> Drop for LargeBuf<T> {
    fn drop(&mut self) {
        // SAFETY: allocated in `zeroed` with exactly this layout.
        unsafe { dealloc(self.ptr.as_ptr().cast(), self.layout) }
    }
}

impl<T: ZeroBits> Deref for LargeBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `ptr` holds `len` initialised values (zero-filled at allocation) for the
        // buffer's lifetime.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: ZeroBits> DerefMut for LargeBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and `&mut self` makes this the only reference.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: ZeroBits> Clone for LargeBuf<T> {
    fn clone(&self) -> Self {
        Self::from_slice(self)
    }
}

impl<T: ZeroBits> PartialEq for LargeBuf<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T: ZeroBits> std::fmt::Debug for LargeBuf<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LargeBuf")
            .field("len", &self.len)
            .field("huge_aligned", &self.is_huge_aligned())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_and_large_buffers_are_zeroed_writable_and_clone_equal() {
        for len in [0usize, 1, 1000, HUGE_PAGE / 4 + 3] {
            let mut b = LargeBuf::<f32>::zeroed(len);
            assert_eq!(b.len(), len);
            assert!(b.iter().all(|&v| v == 0.0));
            for (i, v) in b.iter_mut().enumerate() {
                *v = i as f32;
            }
            let c = b.clone();
            assert_eq!(b, c);
            assert_eq!(b.is_huge_aligned(), len * 4 >= HUGE_PAGE);
            if b.is_huge_aligned() {
                assert_eq!(b.as_ptr() as usize % HUGE_PAGE, 0);
            }
            assert_eq!(LargeBuf::from_slice(&c), b);
        }
        let q = LargeBuf::<i16>::zeroed(HUGE_PAGE / 2);
        assert!(q.is_huge_aligned() && q.iter().all(|&v| v == 0));
    }
}
