//! Golden parity of the Rust LSTM with torch: `training/export.py` wrote each model in
//! `tests/fixtures/` with torch's float64 outputs on raw inputs; every tick must agree within
//! the golden file's tolerance (1e-5 absolute, docs/weights.md), in window and streaming mode.
//! A missing fixture fails the test: the files are committed, so absence is a bug.
//! Also: a tick allocates nothing, in either mode (counted by this binary's allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::sync::Arc;

use kinred_core::lstm_codec::LstmEncoder;
use kinred_core::nn::{Golden, LstmMode, LstmModel};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures").join(name)
}

fn load_pair(model: &str) -> (LstmModel, Golden) {
    let mp = fixture(&format!("{model}.json"));
    let gp = fixture(&format!("{model}.golden.json"));
    for p in [&mp, &gp] {
        assert!(p.is_file(), "fixture {} is missing (written by training/export.py, committed)", p.display());
    }
    let m = LstmModel::load(&mp).unwrap_or_else(|e| panic!("{e}"));
    let g = Golden::load(&gp).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(g.model_file(), format!("{model}.json"), "golden file names another model");
    (m, g)
}

/// Runs the encoder over the golden inputs and checks every tick's raw output against torch's;
/// returns the largest difference.
fn check(model: &str, mode: LstmMode) -> f64 {
    let (m, g) = load_pair(model);
    assert_eq!(m.mode(), mode);
    assert_eq!(g.dof(), m.input_size());
    assert!(g.tolerance() <= 1e-5, "golden tolerance {} is looser than the spec's 1e-5", g.tolerance());
    if mode == LstmMode::Window {
        // the ring buffer must have wrapped for the check to mean anything
        assert!(g.len() > m.timestep(), "golden has {} ticks, window {}", g.len(), m.timestep());
    }
    let mut enc = LstmEncoder::new(Arc::new(m));
    let (mut flags, mut outs) = (Vec::new(), Vec::new());
    enc.encode_outputs_into(g.inputs(), &mut flags, &mut outs).unwrap();
    assert_eq!(outs.len(), g.len());
    let mut worst = 0.0f64;
    for (t, (rust, torch)) in outs.iter().zip(g.outputs()).enumerate() {
        let d = (rust - torch).abs();
        assert!(d <= g.tolerance(), "{model} tick {t}: rust {rust} torch {torch} (|diff| {d:e})");
        // eq. 3.6, first sample always sent
        assert_eq!(flags[t], t == 0 || *rust > 0.0);
        worst = worst.max(d);
    }
    // also through push one sample at a time
    enc.reset();
    for (t, x) in g.inputs().chunks(g.dof()).enumerate() {
        enc.push(x).unwrap();
        assert_eq!(enc.last_output(), outs[t]);
    }
    eprintln!("{model}: {} ticks, max |rust - torch| = {worst:e}", g.len());
    worst
}

#[test]
fn window_model_matches_torch() {
    check("lstm_window", LstmMode::Window);
}

#[test]
fn streaming_model_matches_torch() {
    check("lstm_streaming", LstmMode::Streaming);
}

/// Counts the allocations of the current thread (tests run on parallel threads).
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the allocator also runs while a thread's locals are being destroyed
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards every call unchanged to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn a_tick_allocates_nothing() {
    // the counter sees this thread's allocations at all
    let probe = allocations();
    std::hint::black_box(vec![0u8; 16]);
    assert!(allocations() > probe);
    for model in ["lstm_window", "lstm_streaming"] {
        let (m, g) = load_pair(model);
        let mut enc = LstmEncoder::new(Arc::new(m));
        let rows: Vec<&[f64]> = g.inputs().chunks(g.dof()).collect();
        let before = allocations();
        let mut sent = 0;
        // several passes: the window's ring buffer wraps many times
        for _ in 0..5 {
            for x in &rows {
                sent += enc.push(x).unwrap() as u32;
            }
        }
        enc.reset();
        sent += enc.push(rows[0]).unwrap() as u32;
        assert_eq!(allocations() - before, 0, "{model}: allocations during {} ticks", 5 * rows.len() + 1);
        assert!(sent >= 2, "{model}: the first sample after construction and after reset is sent");
    }
}
