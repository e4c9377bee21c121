//! Rendering allocates nothing per frame once its scratch has been used at the resolution (exactly
//! nothing for `render_env`; for `render_batch`, nothing beyond the rare growth of rayon's queues).
//!
//! A counting global allocator is installed for this test binary only; it counts the allocations made
//! while `COUNTING` is set (the one test of this binary runs alone, so nothing else allocates then).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use sim::{
    BatchScratch, EnvConfig, RenderConfig, RenderScratch, Renderer, ScriptedPilot, VecEnv, render_batch,
};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // const-initialised: reading it never allocates, so the allocator may consult it
    static COUNTING_HERE: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) || COUNTING_HERE.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations by this thread while `f` runs (the test harness's own threads may allocate
/// meanwhile, e.g. its timeout bookkeeping on a loaded machine: they are not counted).
fn counted_here(f: impl FnOnce()) -> usize {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING_HERE.with(|c| c.set(true));
    f();
    COUNTING_HERE.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// Allocations by any thread while `f` runs (the rayon workers render on their own threads).
fn counted(f: impl FnOnce()) -> usize {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    f();
    COUNTING.store(false, Ordering::SeqCst);
    ALLOCATIONS.load(Ordering::SeqCst)
}

#[test]
fn rendering_does_not_allocate_per_frame() {
    let cfg = EnvConfig::default();
    let mut venv = VecEnv::new(&cfg, 32, 1).unwrap();
    let pilot = ScriptedPilot::default();
    let mut actions = vec![0.0; 32 * 4];
    let renderer = Renderer::new(&RenderConfig::default(), &venv.shared().camera).unwrap();
    let frame = renderer.frame_len();
    let mut out = vec![0u8; 32 * frame];
    let mut scratch = RenderScratch::new();
    let mut batch = BatchScratch::new();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    // warm up: size the scratches, start the pool's threads
    renderer.render_env(&mut scratch, &venv.envs()[0], &mut out[..frame]);
    for _ in 0..8 {
        pool.install(|| render_batch(&renderer, venv.envs(), &mut batch, &mut out));
    }
    let steps = 30;
    let mut batched = 0;
    for _ in 0..steps {
        pilot.act_batch(&venv, &mut actions);
        venv.step(&actions);
        let single = counted_here(|| {
            for (env, f) in venv.envs().iter().zip(out.chunks_mut(frame)) {
                renderer.render_env(&mut scratch, env, f);
            }
        });
        assert_eq!(single, 0, "Renderer::render_env allocated");
        batched += counted(|| pool.install(|| render_batch(&renderer, venv.envs(), &mut batch, &mut out)));
    }
    // The batch's own code allocates nothing either, but this count sees every thread — rayon's
    // scheduler growing a job queue, the test harness — and a loaded CI box once showed 2 in 30
    // batches. One allocation per frame or per task would be ≥ 32 per batch here.
    assert!(batched < steps, "render_batch allocated {batched} times in {steps} batches of 32 frames");
}
