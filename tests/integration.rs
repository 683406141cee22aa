//! darl's one integration-test binary: runs `target/release/darl` as a user would (from other
//! directories, with nothing exported) over small files the tests write themselves.
#[path = "integration/collect.rs"]
mod collect;
#[path = "integration/common.rs"]
mod common;
#[path = "integration/datasets.rs"]
mod datasets;
#[path = "integration/envs.rs"]
mod envs;
#[path = "integration/experiments.rs"]
mod experiments;
#[path = "integration/fuzz.rs"]
mod fuzz;
#[path = "integration/reliability.rs"]
mod reliability;
#[path = "integration/setup.rs"]
mod setup;
#[path = "integration/sweep.rs"]
mod sweep;
#[path = "integration/train.rs"]
mod train;
