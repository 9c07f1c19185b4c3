//! Speed report (a benchmark, not a test; run it on a quiet machine):
//! `cargo bench -p warp-core --bench engine_speed` (`CFG='{...}'` for task-config overrides).
//!
//! Prints µs per physics step on one thread for an idle hand (free-space motion, the object untouched)
//! and for a contact-rich episode (the palm pushing the box), each a full episode protocol
//! (world build + 2 + 120 + 6·L steps), best of 3.

#[path = "../tests/engine_common/mod.rs"]
mod engine_common;

use engine_common::*;
use std::time::Instant;
use warp_core::rollout::{Engine, Episode, RolloutOptions};

fn us_per_step(e: &Engine, batch: &[Episode]) -> f64 {
    let opts = RolloutOptions {
        num_threads: Some(1),
        ..Default::default()
    };
    (0..3)
        .map(|_| {
            let t = Instant::now();
            let r = e.rollout(batch, &opts).unwrap();
            let steps: u64 = r.iter().map(|r| r.steps).sum();
            t.elapsed().as_secs_f64() * 1e6 / steps as f64
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let cfg = std::env::var("CFG").unwrap_or_else(|_| "{}".into());
    let mut e = engine(&cfg);
    let id = register_box(&mut e, "box", [0.03, 0.03, 0.03]);
    let parked = parked_command();
    let idle: Vec<Episode> = (0..4)
        .map(|i| {
            let plan = (1..=69)
                .map(|k| {
                    let mut c = parked;
                    c[0] = 0.3 + 0.001 * k as f64;
                    c[8 + i] = (0.03 * k as f64).min(1.4);
                    c
                })
                .collect();
            let mut start = parked;
            start[0] = 0.3;
            episode(id, start, plan)
        })
        .collect();
    let push: Vec<Episode> = [-0.02, 0.0, 0.015, 0.03]
        .iter()
        .map(|&off| {
            let mut start = parked;
            start[0] = off;
            start[2] = 0.005;
            let plan = (1..=69)
                .map(|k| {
                    let mut c = start;
                    c[1] = (0.25 - 0.006 * k as f64).max(0.06);
                    c[8] = (0.03 * k as f64).min(1.0);
                    c
                })
                .collect();
            episode(id, start, plan)
        })
        .collect();
    println!("config {cfg}");
    println!(
        "idle hand: {:.1} µs per physics step (1 thread)",
        us_per_step(&e, &idle)
    );
    println!(
        "palm pushing the box: {:.1} µs per physics step (1 thread)",
        us_per_step(&e, &push)
    );
}
