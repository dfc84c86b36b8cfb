//! A persistent worker team for the sample blocks of one batch: spin-then-park threads that
//! take blocks from a shared counter, with the calling thread taking blocks too.
//!
//! # Why not rayon here
//!
//! One MPPI step at K = 5000 is about 0.1-1 ms of work, and waking a sleeping rayon worker on
//! the other core took a median 50-100 us on this machine kind, so two threads gave no gain
//! (0.88x with rayon's pool in a prototype, 1.72x with a persistent busy worker). The workers
//! here spin for [`SPIN`] after each batch before they park, so back-to-back steps find them
//! awake; the caller starts on the blocks at once and takes whatever the workers have not,
//! so a late worker never makes a batch slower than one thread. Results do not depend on the
//! thread count or on which thread ran a block: every block is a pure function of its index.
//!
//! The thread count is [`Team::auto_threads`] unless the workspace sets one: rayon's thread
//! count (`RAYON_NUM_THREADS` sets both), or 1 when the caller is itself a rayon worker.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::Thread;
use std::time::{Duration, Instant};

/// How long a worker spins for the next batch before it parks.
pub const SPIN: Duration = Duration::from_micros(500);

/// One batch: `f(i)` for `i < n`, blocks taken from `next`.
struct Job {
    /// The caller's closure, valid until `done == n` (the caller waits for that).
    f: *const (dyn Fn(usize) + Sync),
    n: usize,
    next: AtomicUsize,
    done: AtomicUsize,
    panicked: AtomicBool,
}

// SAFETY: `f` points to a `Sync` closure that outlives every call made through it (see
// `Job::f`); the rest is atomics.
unsafe impl Send for Job {}
// SAFETY: as above.
unsafe impl Sync for Job {}

impl Job {
    /// Take and run blocks until none is left.
    fn work(&self) {
        loop {
            let i = self.next.fetch_add(1, Ordering::AcqRel);
            if i >= self.n {
                return;
            }
            // SAFETY: i < n, so the caller is still waiting for this block and `f` is alive.
            let f = unsafe { &*self.f };
            if catch_unwind(AssertUnwindSafe(|| f(i))).is_err() {
                self.panicked.store(true, Ordering::Release);
            }
            self.done.fetch_add(1, Ordering::AcqRel);
        }
    }
}

struct Shared {
    job: Mutex<Option<Arc<Job>>>,
    generation: AtomicUsize,
    sleeping: Vec<AtomicBool>,
}

/// The worker team (see the module docs).
pub struct Team {
    shared: Arc<Shared>,
    threads: Vec<Thread>,
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team")
            .field("workers", &self.threads.len())
            .finish()
    }
}

impl Team {
    /// A team with `workers` helper threads (the caller is one more).
    pub fn new(workers: usize) -> Self {
        let shared = Arc::new(Shared {
            job: Mutex::new(None),
            generation: AtomicUsize::new(0),
            sleeping: (0..workers).map(|_| AtomicBool::new(false)).collect(),
        });
        let threads = (0..workers)
            .map(|w| {
                let sh = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("cuniform-team-{w}"))
                    .spawn(move || worker(&sh, w))
                    .expect("spawn a team worker")
                    .thread()
                    .clone()
            })
            .collect();
        Self { shared, threads }
    }

    /// The process-wide team of `threads` threads (`threads - 1` workers, created at first
    /// use and kept).
    pub fn of(threads: usize) -> &'static Team {
        static TEAMS: OnceLock<Mutex<Vec<&'static Team>>> = OnceLock::new();
        let workers = threads.max(1) - 1;
        let mut teams = TEAMS
            .get_or_init(|| Mutex::new(Vec::new()))
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some(t) = teams.iter().find(|t| t.threads.len() == workers) {
            return t;
        }
        let t: &'static Team = Box::leak(Box::new(Team::new(workers)));
        teams.push(t);
        t
    }

    /// The thread count a batch uses when none is set: 1 on a rayon worker thread (the caller
    /// already runs in parallel, e.g. experiment episodes), else
    /// [`rayon::current_num_threads`] (`RAYON_NUM_THREADS`).
    pub fn auto_threads() -> usize {
        if rayon::current_thread_index().is_some() {
            1
        } else {
            rayon::current_num_threads().max(1)
        }
    }

    /// Threads that run a batch (workers and the caller).
    pub fn threads(&self) -> usize {
        self.threads.len() + 1
    }

    /// Run `f(i)` for every `i < n`, on the caller and the workers; returns when all are done.
    /// Panics (after every block has run) if some `f(i)` panicked.
    pub fn run(&self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        if n <= 1 || self.threads.is_empty() {
            (0..n).for_each(f);
            return;
        }
        // SAFETY (lifetime erasure): the job's `f` is only called for i < n, and this function
        // returns only after all n calls have finished (`done == n`).
        let f: &'static (dyn Fn(usize) + Sync) = unsafe { std::mem::transmute(f) };
        let job = Arc::new(Job {
            f,
            n,
            next: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
        });
        *self.shared.job.lock().unwrap_or_else(|e| e.into_inner()) = Some(Arc::clone(&job));
        self.shared.generation.fetch_add(1, Ordering::SeqCst);
        for (t, s) in self.threads.iter().zip(&self.shared.sleeping) {
            if s.load(Ordering::SeqCst) {
                t.unpark();
            }
        }
        job.work();
        while job.done.load(Ordering::Acquire) < n {
            std::hint::spin_loop();
        }
        if job.panicked.load(Ordering::Acquire) {
            panic!("a team worker panicked");
        }
    }
}

fn worker(sh: &Shared, me: usize) {
    let mut seen = 0;
    loop {
        let t0 = Instant::now();
        let mut spins = 0u32;
        loop {
            let g = sh.generation.load(Ordering::SeqCst);
            if g != seen {
                seen = g;
                break;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) && t0.elapsed() > SPIN {
                sh.sleeping[me].store(true, Ordering::SeqCst);
                if sh.generation.load(Ordering::SeqCst) == seen {
                    std::thread::park();
                }
                sh.sleeping[me].store(false, Ordering::SeqCst);
            } else {
                std::hint::spin_loop();
            }
        }
        let job = sh.job.lock().unwrap_or_else(|e| e.into_inner()).clone();
        if let Some(job) = job {
            job.work();
        }
    }
}

/// A raw pointer that may cross threads: for handing disjoint parts of one buffer to the
/// blocks of [`Team::run`].
#[derive(Debug, Clone, Copy)]
pub struct SendPtr<T>(pub *mut T);

// SAFETY: users only form disjoint slices from it (one block, one range).
unsafe impl<T> Send for SendPtr<T> {}
// SAFETY: as above.
unsafe impl<T> Sync for SendPtr<T> {}

impl<T> SendPtr<T> {
    /// The slice `[at, at + len)` of the buffer.
    ///
    /// # Safety
    /// The range must be in bounds and no other live reference may overlap it.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn slice(&self, at: usize, len: usize) -> &mut [T] {
        // SAFETY: the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(at), len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_block_runs_once_for_every_team_size() {
        for workers in 0..3 {
            let team = Team::new(workers);
            for n in [0usize, 1, 2, 7, 100] {
                let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
                for _ in 0..20 {
                    team.run(n, &|i| {
                        hits[i].fetch_add(1, Ordering::Relaxed);
                    });
                }
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 20));
            }
            // After the workers parked.
            std::thread::sleep(SPIN * 4);
            let sum = AtomicUsize::new(0);
            team.run(10, &|i| {
                sum.fetch_add(i, Ordering::Relaxed);
            });
            assert_eq!(sum.load(Ordering::Relaxed), 45);
        }
    }
}
