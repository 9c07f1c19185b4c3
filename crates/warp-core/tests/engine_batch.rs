//! Batches: determinism across thread counts and runs, input errors, divergence isolation, early stop,
//! `observe` = the rollout's first phase, and flat memory over many episodes.

mod engine_common;

use engine_common::*;
use warp_core::rollout::{Engine, Episode, EpisodeResult, RolloutOptions, Status};

/// A plan that drives the open palm into the box at the table centre and pushes it (contact-rich),
/// `offset` shifting the approach sideways so episodes differ.
fn push_plan(offset: f64) -> ([f64; 12], Vec<[f64; 12]>) {
    let mut start = parked_command();
    start[0] = offset;
    start[2] = 0.005;
    let plan = (1..=45)
        .map(|k| {
            let mut c = start;
            c[1] = 0.25 - 0.006 * k as f64;
            c[8] = (0.03 * k as f64).min(1.0);
            c
        })
        .collect();
    (start, plan)
}

fn push_batch(e: &mut Engine) -> Vec<Episode> {
    let id = register_box(e, "box", [0.03, 0.03, 0.03]);
    [-0.02, 0.0, 0.015, 0.03]
        .iter()
        .enumerate()
        .map(|(i, &off)| {
            let (r, p) = push_plan(off);
            let mut ep = episode(id, r, p);
            ep.mass = 0.02 + 0.03 * i as f64;
            ep.friction = [20.0, 1.0, 5.0, 0.5][i];
            ep
        })
        .collect()
}

#[test]
fn results_are_bitwise_identical_for_any_thread_count_and_across_runs() {
    let mut e = engine("{}");
    let batch = push_batch(&mut e);
    let run = |threads| {
        let opts = RolloutOptions {
            record: vec![true; batch.len()],
            num_threads: Some(threads),
            ..Default::default()
        };
        e.rollout(&batch, &opts).unwrap().iter().map(bits).collect::<Vec<_>>()
    };
    let one = run(1);
    assert_eq!(one, run(2), "1 vs 2 threads");
    assert_eq!(one, run(3), "1 vs 3 threads");
    assert_eq!(one, run(1), "two runs on 1 thread");
    // The episodes really touched the box (the test is about contact-rich worlds).
    let r = e.rollout(&batch, &RolloutOptions::default()).unwrap();
    let moved = r
        .iter()
        .filter(|r| (r.final_obj_pos[1] - r.settled_pos[1]).abs() > 0.01)
        .count();
    assert!(moved >= 2, "only {moved} of {} pushes moved the box", r.len());
    // And a fresh engine (same config, same registrations) gives the same results.
    let mut e2 = engine("{}");
    let batch2 = push_batch(&mut e2);
    let r2 = e2.rollout(&batch2, &RolloutOptions::default()).unwrap();
    assert_eq!(
        r.iter().map(bits).collect::<Vec<_>>(),
        r2.iter().map(bits).collect::<Vec<_>>()
    );
}

#[test]
fn bad_input_is_an_error_naming_the_field_before_any_simulation() {
    let mut e = engine("{}");
    let batch = push_batch(&mut e);
    let opts = RolloutOptions::default();
    let err = |mutate: &dyn Fn(&mut Vec<Episode>)| {
        let mut b = batch.clone();
        mutate(&mut b);
        e.rollout(&b, &opts).unwrap_err().to_string()
    };
    let m = err(&|b| b[2].plan[17][4] = f64::NAN);
    assert!(m.starts_with("plans[2][17]") && m.contains("column 4"), "{m}");
    let m = err(&|b| b[1].reset_command[0] = f64::INFINITY);
    assert!(m.starts_with("reset_command[1]"), "{m}");
    let m = err(&|b| b[3].object_id = 7);
    assert!(m.starts_with("object_id[3]") && m.contains("not registered"), "{m}");
    let m = err(&|b| b[0].scale = 0.0);
    assert!(m.starts_with("scale[0]"), "{m}");
    let m = err(&|b| b[0].rotation[(0, 1)] = 0.5);
    assert!(m.starts_with("rotation[0]") && m.contains("not a rotation"), "{m}");
    let m = err(&|b| b[1].mass = -1.0);
    assert!(m.starts_with("mass[1]"), "{m}");
    let m = err(&|b| b[1].friction = f64::NAN);
    assert!(m.starts_with("friction[1]"), "{m}");
    let m = e
        .rollout(
            &batch,
            &RolloutOptions {
                record: vec![true],
                ..Default::default()
            },
        )
        .unwrap_err()
        .to_string();
    assert!(m.starts_with("record"), "{m}");
    let m = e
        .rollout(
            &batch,
            &RolloutOptions {
                num_threads: Some(0),
                ..Default::default()
            },
        )
        .unwrap_err()
        .to_string();
    assert!(m.starts_with("num_threads"), "{m}");
    // A NaN in a plan does not stop `observe`, which ignores plans.
    let mut b = batch.clone();
    b[0].plan[0][0] = f64::NAN;
    assert!(e.observe(&b, None).is_ok());
}

#[test]
fn a_diverging_episode_is_reported_and_leaves_its_neighbours_untouched() {
    // Without effort limits, a 10 m jump of the wrist target accelerates the hand far past any physical
    // speed: that episode must end `diverged`, the others must be exactly what they are when run alone.
    let mut e = engine(r#"{"quirks": {"drive_effort_limits": false}}"#);
    let batch = push_batch(&mut e);
    let mut bad = batch[1].clone();
    for c in bad.plan.iter_mut().skip(5) {
        c[0] = 10.0;
    }
    let mixed = vec![batch[0].clone(), bad, batch[2].clone()];
    let r = e
        .rollout(
            &mixed,
            &RolloutOptions {
                num_threads: Some(2),
                ..Default::default()
            },
        )
        .unwrap();
    assert_eq!(r[1].status, Status::Diverged);
    assert!(r[1].status_reason.contains("speed"), "{}", r[1].status_reason);
    assert!(!r[1].success && !r[1].held && r[1].final_lift.is_nan());
    // It diverged during control step 6, after the warm-up: the observation is kept.
    let c = e.config();
    assert!(
        r[1].steps > c.episode_steps(5) as u64 && r[1].steps <= c.episode_steps(6) as u64,
        "steps {}",
        r[1].steps
    );
    assert!(r[1].palm_pose0.iter().all(|v| v.is_finite()));
    let alone = e
        .rollout(&[batch[0].clone(), batch[2].clone()], &RolloutOptions::default())
        .unwrap();
    for (got, want) in [(&r[0], &alone[0]), (&r[2], &alone[1])] {
        assert_eq!(got.status, Status::Ok);
        assert_eq!(bits(got), bits(want));
    }
}

#[test]
fn observe_is_the_rollouts_reset_and_warm_up() {
    let mut e = engine("{}");
    let batch = push_batch(&mut e);
    let obs = e.observe(&batch, None).unwrap();
    let full = e.rollout(&batch, &RolloutOptions::default()).unwrap();
    let c = e.config();
    for (o, r) in obs.iter().zip(&full) {
        assert_eq!(o.steps as usize, c.timing.steps_before_object + c.timing.warmup_steps);
        assert_eq!(r.steps as usize, c.episode_steps(45));
        assert_eq!(o.palm_pose0.map(f64::to_bits), r.palm_pose0.map(f64::to_bits));
        assert_eq!(o.obj_pose0.map(f64::to_bits), r.obj_pose0.map(f64::to_bits));
        assert_eq!(o.settled_pos.map(f64::to_bits), r.settled_pos.map(f64::to_bits));
    }
}

#[test]
fn traces_start_with_the_observation_and_follow_the_plan() {
    let mut e = engine("{}");
    let batch = push_batch(&mut e);
    let record = vec![false, true, false, true];
    let r = e
        .rollout(
            &batch,
            &RolloutOptions {
                record: record.clone(),
                ..Default::default()
            },
        )
        .unwrap();
    for (i, res) in r.iter().enumerate() {
        assert_eq!(res.trace.is_some(), record[i]);
        if let Some(t) = &res.trace {
            assert_eq!(t.palm_pose.len(), batch[i].plan.len() + 1);
            assert_eq!(t.obj_pose[0], res.obj_pose0);
            assert_eq!(t.palm_pose[0], res.palm_pose0);
            assert_eq!(t.obj_pose.last().unwrap()[..3], res.final_obj_pos);
        }
    }
    let stacked = warp_core::rollout::stack_traces(&r);
    assert_eq!(stacked.index, vec![1, 3]);
    assert_eq!(stacked.steps, 46);
    assert_eq!(stacked.palm_pose.len(), 2 * 46 * 7);
    assert_eq!(stacked.joint_pos.len(), 2 * 46 * 17);
    assert_eq!(stacked.contact.len(), 2 * 46 * 2);
    assert_eq!(stacked.obj_pose[46 * 7..46 * 7 + 7], r[3].obj_pose0);
}

fn early_and_full(e: &Engine, ep: &Episode) -> (EpisodeResult, EpisodeResult) {
    let opts = RolloutOptions {
        early_stop: true,
        ..Default::default()
    };
    let stopped = e.rollout(std::slice::from_ref(ep), &opts).unwrap().pop().unwrap();
    let full = e
        .rollout(std::slice::from_ref(ep), &RolloutOptions::default())
        .unwrap()
        .pop()
        .unwrap();
    (stopped, full)
}

#[test]
fn early_stop_ends_episodes_whose_object_rests_out_of_reach() {
    // The hand stays parked 25 cm from the resting box: decided from the first control step on, so the
    // episode stops after `quiet_steps` of them, with the full rollout's outcome.
    let mut e = engine("{}");
    let id = register_box(&mut e, "box", [0.03, 0.03, 0.03]);
    let parked = parked_command();
    let (stopped, full) = early_and_full(&e, &episode(id, parked, vec![parked; 30]));
    let c = e.config();
    assert_eq!(stopped.steps as usize, c.episode_steps(c.early_stop.quiet_steps));
    assert_eq!(full.steps as usize, c.episode_steps(30));
    assert_eq!(
        (stopped.success, stopped.held, stopped.status),
        (full.success, full.held, full.status)
    );
    assert!((stopped.final_obj_pos[2] - full.final_obj_pos[2]).abs() < 1e-4);
}

#[test]
fn early_stop_waits_while_the_rest_of_the_plan_reaches_the_object() {
    // Parked for 10 frames, then the wrist sweeps onto the box: the object rests out of touch at first, but
    // the plan's path comes back to it, so nothing stops before the sweep; after it the hand parks beside
    // the box and the outcome is the full rollout's.
    let mut e = engine("{}");
    let id = register_box(&mut e, "box", [0.03, 0.03, 0.03]);
    let parked = parked_command();
    let mut plan = vec![parked; 10];
    for k in 1..=15 {
        let mut f = parked;
        f[1] = 0.25 * (1.0 - k as f64 / 15.0);
        f[2] = 0.15 - 0.1 * k as f64 / 15.0;
        plan.push(f);
    }
    plan.extend(vec![*plan.last().unwrap(); 10]);
    let ep = episode(id, parked, plan.clone());
    let (stopped, full) = early_and_full(&e, &ep);
    let c = e.config();
    assert!(
        stopped.steps as usize > c.episode_steps(25),
        "stopped at step {}",
        stopped.steps
    );
    assert_eq!(
        (stopped.success, stopped.held, stopped.status),
        (full.success, full.held, full.status)
    );
    // Contact-rich pushes from several offsets: whatever stops early ends as the full rollout does.
    let batch: Vec<Episode> = (0..6)
        .map(|i| {
            let (start, plan) = push_plan(-0.05 + 0.02 * i as f64);
            episode(id, start, plan)
        })
        .collect();
    let opts = RolloutOptions {
        early_stop: true,
        ..Default::default()
    };
    let stopped = e.rollout(&batch, &opts).unwrap();
    let full = e.rollout(&batch, &RolloutOptions::default()).unwrap();
    for (s, f) in stopped.iter().zip(&full) {
        assert_eq!((s.success, s.held, s.status), (f.success, f.held, f.status));
        assert!(s.steps <= f.steps);
    }
    // The same sweep cut off before it reaches the box is decided at once.
    let (cut, _) = early_and_full(&e, &episode(id, parked, plan[..10].to_vec()));
    assert_eq!(cut.steps as usize, c.episode_steps(c.early_stop.quiet_steps));
}

#[cfg(target_os = "linux")]
fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[cfg(target_os = "linux")]
#[test]
fn memory_stays_flat_over_ten_thousand_episodes() {
    // Short episodes (1 warm-up step, 2-frame plans) so 10,000 worlds are built and dropped quickly.
    let mut e = engine(r#"{"timing": {"warmup_steps": 1, "steps_before_object": 0}}"#);
    let id = register_box(&mut e, "box", [0.03, 0.03, 0.03]);
    let parked = parked_command();
    let batch: Vec<Episode> = (0..1000).map(|_| episode(id, parked, vec![parked; 2])).collect();
    let opts = RolloutOptions::default();
    e.rollout(&batch, &opts).unwrap(); // warm the allocator and the thread pool
    let before = rss_kib();
    for _ in 0..10 {
        let r = e.rollout(&batch, &opts).unwrap();
        assert!(r.iter().all(|r| r.status == Status::Ok));
    }
    let after = rss_kib();
    println!("RSS before {before} KiB, after 10,000 more episodes {after} KiB");
    assert!(
        after < before + 20 * 1024,
        "RSS grew by {} KiB over 10,000 episodes",
        after.saturating_sub(before)
    );
}
