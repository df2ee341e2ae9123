//! The global allocator of the plant and controller: counts heap allocations inside the tick loop, and
//! serves small blocks there from a fixed pool in static memory instead of the system heap.
//!
//! Why the pool: iceoryx2 0.10 allocates one 48-byte `Rc` per loaned sample inside
//! `Publisher::loan_uninit` (there is no loan API without it). On the tick path that would be a malloc per
//! publish, and so would any small block a library allocates inside a law's step. While a
//! [`RealtimeWindow`] is open, blocks of up to [`POOL_BLOCK`] bytes come from a 64-slot pool claimed with one atomic compare-and-swap on a bitmap (no lock, no syscall, no page fault: the pool
//! is static and touched before the loop) and are returned the same way. Everything else, and anything
//! that does not fit, goes to the system heap and is counted; the loops' test requires that count to be 0.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Largest block the pool serves, bytes (a PANOC workspace of the longest horizon fits).
pub const POOL_BLOCK: usize = 1024;
/// Largest alignment the pool serves (the pool's own).
const POOL_ALIGN: usize = 64;
const POOL_SLOTS: usize = 64;

#[repr(C, align(64))]
struct Pool(UnsafeCell<[[u8; POOL_BLOCK]; POOL_SLOTS]>);

// SAFETY: slots are handed out exclusively through the USED bitmap; no two owners share a slot.
unsafe impl Sync for Pool {}

static POOL: Pool = Pool(UnsafeCell::new([[0; POOL_BLOCK]; POOL_SLOTS]));
/// Bit i set: slot i is in use.
static USED: AtomicU64 = AtomicU64::new(0);
static WINDOW_OPEN: AtomicBool = AtomicBool::new(false);
static HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

fn pool_range() -> (usize, usize) {
    let start = POOL.0.get() as usize;
    (start, start + POOL_BLOCK * POOL_SLOTS)
}

fn in_pool(ptr: *mut u8) -> Option<usize> {
    let (start, end) = pool_range();
    let p = ptr as usize;
    (start..end).contains(&p).then(|| (p - start) / POOL_BLOCK)
}

/// Claims a free slot, or None if the pool is full.
fn claim_slot() -> Option<*mut u8> {
    let mut used = USED.load(Ordering::Acquire);
    loop {
        let free = !used;
        if free == 0 {
            return None;
        }
        let slot = free.trailing_zeros() as usize;
        match USED.compare_exchange_weak(
            used,
            used | (1 << slot),
            Ordering::AcqRel,
            Ordering::Acquire,
        ) {
            Ok(_) => return Some((pool_range().0 + slot * POOL_BLOCK) as *mut u8),
            Err(now) => used = now,
        }
    }
}

fn release_slot(slot: usize) {
    USED.fetch_and(!(1u64 << slot), Ordering::AcqRel);
}

pub struct CountingAllocator;

impl CountingAllocator {
    /// Inside an open window: pool if it fits, else the system heap (counted).
    fn window_alloc(&self, layout: Layout) -> Option<*mut u8> {
        if !WINDOW_OPEN.load(Ordering::Relaxed) {
            return None;
        }
        if layout.size() <= POOL_BLOCK && layout.align() <= POOL_ALIGN {
            if let Some(ptr) = claim_slot() {
                POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
                return Some(ptr);
            }
        }
        HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        None
    }
}

// SAFETY: pool blocks are POOL_BLOCK bytes at POOL_ALIGN alignment and are only handed out for layouts
// that fit; every other request is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if let Some(ptr) = self.window_alloc(layout) {
            return ptr;
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if let Some(ptr) = self.window_alloc(layout) {
            // SAFETY: the block holds at least layout.size() bytes.
            unsafe { ptr.write_bytes(0, layout.size()) };
            return ptr;
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if in_pool(ptr).is_some() || WINDOW_OPEN.load(Ordering::Relaxed) {
            // SAFETY: new_size is non-zero and fits the alignment, as the caller guarantees.
            let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
            // SAFETY: forwarded contracts of alloc/dealloc.
            unsafe {
                let new = self.alloc(new_layout);
                if !new.is_null() {
                    std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                    self.dealloc(ptr, layout);
                }
                return new;
            }
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if let Some(slot) = in_pool(ptr) {
            release_slot(slot);
            return;
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// What happened inside a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowCounts {
    /// Allocations that went to the system heap (malloc): must be 0 on the tick path.
    pub heap: u64,
    /// Small blocks served from the static pool.
    pub pool: u64,
}

/// Opens the real-time window: from now on small blocks come from the pool, heap use is counted.
pub fn open_realtime_window() -> RealtimeWindow {
    prefault_pool();
    let heap = HEAP_ALLOCATIONS.load(Ordering::SeqCst);
    let pool = POOL_ALLOCATIONS.load(Ordering::SeqCst);
    WINDOW_OPEN.store(true, Ordering::SeqCst);
    RealtimeWindow { heap, pool }
}

/// Writes to every free slot once (each page of the pool holds whole slots) so that no page faults inside
/// the loop.
fn prefault_pool() {
    let mut claimed = [std::ptr::null_mut::<u8>(); POOL_SLOTS];
    let mut n = 0;
    while let Some(ptr) = claim_slot() {
        // SAFETY: the slot was just claimed, so it is ours; POOL_BLOCK bytes are valid.
        unsafe { std::ptr::write_volatile(ptr, 0) };
        claimed[n] = ptr;
        n += 1;
    }
    for ptr in &claimed[..n] {
        if let Some(slot) = in_pool(*ptr) {
            release_slot(slot);
        }
    }
}

pub struct RealtimeWindow {
    heap: u64,
    pool: u64,
}

impl RealtimeWindow {
    /// Closes the window and returns the counts made inside it (by any thread).
    pub fn close(self) -> WindowCounts {
        WINDOW_OPEN.store(false, Ordering::SeqCst);
        WindowCounts {
            heap: HEAP_ALLOCATIONS.load(Ordering::SeqCst) - self.heap,
            pool: POOL_ALLOCATIONS.load(Ordering::SeqCst) - self.pool,
        }
    }
}
