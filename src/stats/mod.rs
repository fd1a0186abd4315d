//! The study's statistics, one short function per statistic.
//!
//! Two samples of final scores are compared with [`compare::compare`]
//! (Shapiro–Wilk, then Welch's t-test or Mann–Whitney U), and methods over
//! many runs and tasks are summarised the rliable way by
//! [`aggregate::aggregate`] (IQM, mean, median, optimality gap with
//! stratified bootstrap intervals) and
//! [`aggregate::probability_of_improvement`]. Every statistic follows the
//! definition of scipy.stats or rliable; `tests/stats_reference.rs` checks
//! them against values those libraries computed
//! (`scripts/stats_reference.py`).

pub mod aggregate;
pub mod bootstrap;
pub mod cli;
pub mod compare;
pub mod describe;
pub mod mann_whitney;
pub mod rank;
pub mod scores;
pub mod shapiro;
pub mod welch;
