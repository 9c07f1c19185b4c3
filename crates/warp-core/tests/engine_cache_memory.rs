//! The heap size of one warm-up cache entry (`rollout::WARMUP_ENTRY_BYTES`). Its own test binary: the
//! counting allocator sees every thread, so no other test may run beside it.

mod engine_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicIsize, Ordering};

use engine_common::*;
use nalgebra::Point3;
use warp_core::rollout::{Engine, WARMUP_ENTRY_BYTES};

/// Counts live heap bytes.
struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LIVE.fetch_add(new as isize - l.size() as isize, Ordering::Relaxed);
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Registers a built-in object (assets/objects/meshdata/NAME/coacd pieces). Returns its id.
fn register_builtin(e: &mut Engine, name: &str) -> usize {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/objects/meshdata")
        .join(name)
        .join("coacd");
    let mut pieces: Vec<Vec<Point3<f64>>> = Vec::new();
    for k in 0.. {
        let p = dir.join(format!("coacd_convex_piece_{k}.obj"));
        if !p.exists() {
            break;
        }
        pieces.push(warp_core::mesh::read_obj(&p).unwrap());
    }
    assert!(!pieces.is_empty(), "no pieces under {}", dir.display());
    let surface: Vec<Point3<f64>> = pieces.concat();
    e.register_object(name, &pieces, &surface).unwrap()
}

#[test]
fn one_cache_entry_holds_about_warmup_entry_bytes() {
    // Live heap bytes kept by the cache per warm-up (everything else of an episode is freed when it
    // ends). The built-in mug is the largest built-in object (22 convex pieces).
    let mut e = engine("{}");
    let ids = [
        register_box(&mut e, "box", [0.03; 3]),
        register_builtin(&mut e, "bottle"),
        register_builtin(&mut e, "mug"),
    ];
    let ep = |id, k: usize| {
        let mut start = parked_command();
        start[0] = 0.001 * k as f64;
        let mut ep = episode(id, start, Vec::new());
        ep.scale = if id == ids[0] { 1.0 } else { 0.08 };
        ep
    };
    e.observe(&[ep(ids[0], 99)], Some(1)).unwrap(); // the thread pool and the cache's maps
    e.clear_warmup_cache();
    for (name, id) in ["box", "bottle", "mug"].into_iter().zip(ids) {
        let before = LIVE.load(Ordering::SeqCst);
        let k = 4;
        e.observe(&(0..k).map(|i| ep(id, i)).collect::<Vec<_>>(), Some(1))
            .unwrap();
        let per_entry = (LIVE.load(Ordering::SeqCst) - before) / k as isize;
        println!("{name}: {per_entry} bytes per warm-up cache entry");
        assert!(
            per_entry > 0 && (per_entry as usize) < WARMUP_ENTRY_BYTES,
            "{name}: {per_entry} bytes per entry"
        );
        e.clear_warmup_cache();
    }
}
