//! Criterion benches of the kinred hot path live in benches/.
