//! Warm-up reuse (`rollout` module docs): episodes continued from a cached world after warm-up are bitwise
//! the episodes simulated from scratch, and the cache is an LRU of bounded size (the size of one entry:
//! `engine_cache_memory.rs`).

mod engine_common;

use engine_common::*;
use warp_core::rollout::{Episode, EpisodeResult, RolloutOptions};

fn all_bits(r: &[EpisodeResult]) -> Vec<Vec<u64>> {
    r.iter().map(bits).collect()
}

/// The palm sweeping into the box from `start` (contact-rich), fingers closing at `close` per frame.
fn push(start: [f64; 12], frames: usize, close: f64) -> Vec<[f64; 12]> {
    (1..=frames)
        .map(|k| {
            let mut c = start;
            c[1] = (start[1] - 0.006 * k as f64).max(-0.02);
            c[8] = (close * k as f64).min(1.2);
            c[9] = (close * k as f64).min(1.2);
            c
        })
        .collect()
}

/// Episodes with several distinct warm-ups (hand far from the box, and hand pressed against it through
/// the warm-up so the cached world holds hand–object contacts), some sharing a warm-up with different plans.
fn batch(id: usize) -> Vec<Episode> {
    let mut out = Vec::new();
    for (i, &(x, y)) in [(-0.02, 0.25), (0.015, 0.25), (0.0, 0.04), (0.01, 0.035)]
        .iter()
        .enumerate()
    {
        let mut start = parked_command();
        start[0] = x;
        start[1] = y;
        start[2] = 0.005;
        for (j, close) in [0.03, 0.05].into_iter().enumerate() {
            let mut ep = episode(id, start, push(start, 30 + 5 * j, close));
            ep.mass = 0.02 + 0.03 * i as f64;
            ep.friction = [20.0, 1.0, 5.0, 0.5][i];
            out.push(ep);
        }
    }
    out
}

fn recorded(n: usize, early_stop: bool) -> RolloutOptions {
    RolloutOptions {
        record: vec![true; n],
        early_stop,
        num_threads: Some(2),
    }
}

#[test]
fn episodes_continued_from_cached_warmups_are_bitwise_those_from_scratch() {
    // Default physics, the challenge profile, and the two hand–object friction hooks (whose per-contact
    // state the snapshot carries), with the least number of warm-ups that must end in hand–object contact
    // (the snapshot's contacts matter). Challenge's 1 N·m fingers yield to the pressed box and leave it, so
    // its contact case runs at a 20 N·m finger effort.
    for (cfg, min_touching) in [
        ("{}", 2),
        (r#"{"profile": "challenge"}"#, 0),
        (
            r#"{"profile": "challenge", "hand_model": {"finger_drive": {"max_force": 20}}}"#,
            2,
        ),
        (r#"{"contact": {"friction_anchors": true}}"#, 2),
        (r#"{"contact": {"friction_creep": 0.0002}}"#, 2),
    ] {
        let mut scratch = engine(cfg);
        scratch.set_warmup_cache(0);
        let mut cached = engine(cfg);
        let (a, b) = (
            register_box(&mut scratch, "box", [0.03; 3]),
            register_box(&mut cached, "box", [0.03; 3]),
        );
        let (eps, eps_c) = (batch(a), batch(b));
        let n = eps.len();

        let want_obs = scratch.observe(&eps, Some(2)).unwrap();
        let want = scratch.rollout(&eps, &recorded(n, false)).unwrap();
        let want_stop = scratch.rollout(&eps, &recorded(n, true)).unwrap();
        assert_eq!(
            scratch.warmup_cache_stats().misses,
            0,
            "{cfg}: capacity 0 simulates from scratch"
        );
        // Warm-ups that end with hand–object contact: at least `min_touching` of the pressed starts.
        let touching = want
            .iter()
            .filter(|r| r.trace.as_ref().unwrap().contact[0][0] > 0.0)
            .count();
        assert!(
            touching >= min_touching,
            "{cfg}: only {touching} warm-ups end with hand–object contact"
        );

        // observe (simulates the 4 warm-ups), then rollout from the cached worlds, as training does.
        assert_eq!(
            all_bits(&cached.observe(&eps_c, Some(2)).unwrap()),
            all_bits(&want_obs),
            "{cfg}: observe"
        );
        let s = cached.warmup_cache_stats();
        assert_eq!(
            (s.misses, s.hits, s.entries),
            (4, 0, 4),
            "{cfg}: one warm-up per distinct episode start"
        );
        assert_eq!(
            all_bits(&cached.rollout(&eps_c, &recorded(n, false)).unwrap()),
            all_bits(&want),
            "{cfg}: rollout"
        );
        assert_eq!(
            all_bits(&cached.rollout(&eps_c, &recorded(n, true)).unwrap()),
            all_bits(&want_stop),
            "{cfg}: early stop"
        );
        // Other plans on the same warm-ups (a later training iteration), on one thread.
        let mut later = eps_c.clone();
        for ep in &mut later {
            ep.plan.reverse();
        }
        let mut later_scratch = eps.clone();
        for ep in &mut later_scratch {
            ep.plan.reverse();
        }
        let opts = RolloutOptions {
            num_threads: Some(1),
            ..recorded(n, false)
        };
        assert_eq!(
            all_bits(&cached.rollout(&later, &opts).unwrap()),
            all_bits(&scratch.rollout(&later_scratch, &opts).unwrap()),
            "{cfg}: later"
        );
        let s = cached.warmup_cache_stats();
        assert_eq!(
            (s.misses, s.hits),
            (4, 12),
            "{cfg}: every later call reused the 4 warm-ups"
        );
    }
}

#[test]
fn observe_fills_a_bounded_lru_and_rollout_alone_does_not() {
    let mut scratch = engine("{}");
    scratch.set_warmup_cache(0);
    let mut e = engine("{}");
    let (a, b) = (
        register_box(&mut scratch, "box", [0.03; 3]),
        register_box(&mut e, "box", [0.03; 3]),
    );
    // Three distinct warm-ups, one short plan each.
    let eps = |id| -> Vec<Episode> {
        (0..3)
            .map(|i| {
                let mut start = parked_command();
                start[0] = 0.01 * i as f64;
                episode(id, start, vec![start; 2])
            })
            .collect()
    };
    let (eps_a, eps_b) = (eps(a), eps(b));
    let opts = RolloutOptions::default();
    let want = all_bits(&scratch.rollout(&eps_a, &opts).unwrap());
    assert_eq!(all_bits(&e.rollout(&eps_b, &opts).unwrap()), want);
    let s = e.warmup_cache_stats();
    assert_eq!(
        (s.entries, s.misses, s.hits),
        (0, 3, 0),
        "a rollout alone caches nothing"
    );

    e.set_warmup_cache(2);
    e.observe(&eps_b, Some(1)).unwrap(); // one thread: warm-ups 0, 1, 2 in order, 0 evicted
    let s = e.warmup_cache_stats();
    assert_eq!((s.capacity, s.entries, s.misses), (2, 2, 6));
    // The rollout finds 1 and 2; 0 is simulated again, not cached.
    assert_eq!(all_bits(&e.rollout(&eps_b, &opts).unwrap()), want);
    let s = e.warmup_cache_stats();
    assert_eq!((s.entries, s.misses, s.hits), (2, 7, 2));
    // Least recently used goes first: after using 1, shrinking to one entry keeps 1, drops 2.
    let hits = |e: &warp_core::rollout::Engine, eps: &[Episode]| {
        let before = e.warmup_cache_stats().hits;
        e.rollout(eps, &opts).unwrap();
        e.warmup_cache_stats().hits - before
    };
    assert_eq!(hits(&e, &eps_b[1..2]), 1);
    e.set_warmup_cache(1);
    assert_eq!(e.warmup_cache_stats().entries, 1);
    assert_eq!((hits(&e, &eps_b[2..]), hits(&e, &eps_b[1..2])), (0, 1));
    // 0 turns reuse off and empties the cache.
    e.set_warmup_cache(0);
    assert_eq!(all_bits(&e.rollout(&eps_b, &opts).unwrap()), want);
    assert_eq!(e.warmup_cache_stats().entries, 0);
}

#[test]
fn a_warmup_that_diverged_is_reused_as_the_same_divergence() {
    // A speed limit the object breaks while it settles onto the table: every warm-up diverges.
    let cfg = r#"{"divergence": {"max_object_speed": 1e-6}}"#;
    let mut scratch = engine(cfg);
    scratch.set_warmup_cache(0);
    let mut cached = engine(cfg);
    let (a, b) = (
        register_box(&mut scratch, "box", [0.03; 3]),
        register_box(&mut cached, "box", [0.03; 3]),
    );
    let (eps, eps_c) = (batch(a)[..2].to_vec(), batch(b)[..2].to_vec());
    let want = scratch.rollout(&eps, &recorded(2, false)).unwrap();
    assert!(
        want.iter()
            .all(|r| r.status == warp_core::rollout::Status::Diverged && r.trace.is_none())
    );
    assert_eq!(
        all_bits(&cached.observe(&eps_c, None).unwrap()),
        all_bits(&scratch.observe(&eps, None).unwrap())
    );
    assert_eq!(
        all_bits(&cached.rollout(&eps_c, &recorded(2, false)).unwrap()),
        all_bits(&want)
    );
    assert_eq!(
        cached.warmup_cache_stats().hits,
        1,
        "the diverged warm-up was cached and reused"
    );
}
