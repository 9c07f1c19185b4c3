//! dexwarp core: warp one grasp-and-lift demonstration with a 12-D action and replay the warped plan
//! on a simulated LinkerHand O6, thousands of episodes in parallel, deterministically.
//!
//! Kernels (pure math, `method.md` §1–3): [`euler`], [`demo`], [`warp`], [`plan`].
//! Physics (the challenge task, `task-spec.md` §12): [`mesh`], [`hand`], [`object`], [`task`], [`friction`], [`projection`], [`scene`],
//! [`rollout`].

pub mod error;

pub mod demo;
pub mod euler;
pub mod parallel;
pub mod plan;
pub mod warp;

pub mod friction;
pub mod hand;
pub mod mesh;
pub mod object;
pub mod projection;
pub mod rollout;
pub mod scene;
pub mod task;

pub use error::{Error, Result};
