//! Running a plan: `jobs` files at once, all on one pool of `threads` workers.
//!
//! Each of `jobs` lanes (plain threads that only wait) takes the next task and runs it on the
//! shared rayon pool, whose size is the only number of threads that compute. A task's own
//! parallel work (the kernel's rows, PNG compression overlapped with it) runs on the same pool,
//! so files running at once share the cores instead of each starting a pool of its own: small
//! maps run many at once, a single huge map gets every worker as the others finish. The front
//! end sets [`crate::commands::RunOptions::in_caller_pool`] in each task's options for that.
//!
//! Outcomes are returned in task order, whatever order the tasks finished in.

use std::convert::Infallible;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::Task;
use crate::error::{Error, Result};

/// How a plan runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    /// Files at once; 0 is two per worker thread ([`Schedule::concurrent_files`]).
    pub jobs: usize,
    /// Worker threads of the shared pool; 0 is one per core.
    pub threads: usize,
    /// Start no new task once one has failed.
    pub fail_fast: bool,
}

impl Schedule {
    /// The pool's size: `threads`, or the number of cores for 0.
    pub fn worker_threads(&self) -> usize {
        if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }

    /// Files at once: `jobs`, or two per worker thread for 0. A file spends part of its time
    /// waiting on the disk (each output is synced before it is renamed into place); with a
    /// second file per worker queued, the worker runs that one meanwhile. Measured on 256 maps
    /// of 512 x 512 on 2 cores: median 1.20 s with 4 files in flight against 1.44 s with 2.
    pub fn concurrent_files(&self) -> usize {
        if self.jobs > 0 {
            self.jobs
        } else {
            2 * self.worker_threads()
        }
    }
}

/// What happened to one task.
#[derive(Debug)]
pub enum Outcome<R, E = String> {
    /// It ran and succeeded, in `ms` milliseconds.
    Done {
        /// What the task returned.
        result: R,
        /// Wall time of the task.
        ms: f64,
    },
    /// It ran and failed.
    Failed {
        /// The error (for a panic: its message, through `E: From<String>`).
        error: E,
        /// Wall time until it failed.
        ms: f64,
    },
    /// It had started when the run was interrupted; its outputs were not written.
    Interrupted,
    /// It was not started (an earlier failure under `fail_fast`, or an interruption).
    NotRun,
}

/// Progress, reported on the calling thread as tasks start and finish.
pub enum Event<'a, R, E = String> {
    /// Task `index` started.
    Started {
        /// Its position in the task list.
        index: usize,
    },
    /// Task `index` finished.
    Finished {
        /// Its position in the task list.
        index: usize,
        /// How it ended.
        outcome: &'a Outcome<R, E>,
    },
}

enum Message<R, E> {
    Started(usize),
    Finished(usize, Outcome<R, E>),
}

/// Runs every task with `exec` as `schedule` says, calling `on_event` on this thread as tasks
/// start and finish. A task that panics is a failed task, never a crash of the batch.
///
/// When `interrupted` becomes true (a signal handler sets it), no new task starts and
/// `on_interrupt` is called at once with the outcomes so far (started, unfinished tasks as
/// [`Outcome::Interrupted`]); it must not return (it ends the process).
pub fn run<W: Sync, R: Send, E: Send + From<String>>(
    tasks: &[Task<W>],
    schedule: &Schedule,
    interrupted: &AtomicBool,
    mut on_event: impl FnMut(Event<R, E>),
    on_interrupt: impl FnOnce(Vec<Outcome<R, E>>) -> Infallible,
    exec: impl Fn(&Task<W>) -> std::result::Result<R, E> + Sync,
) -> Result<Vec<Outcome<R, E>>> {
    let threads = schedule.worker_threads();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::InvalidOption(format!("cannot start {threads} worker threads: {e}")))?;
    let lanes = schedule.concurrent_files().clamp(1, tasks.len().max(1));
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let mut outcomes: Vec<Option<Outcome<R, E>>> = (0..tasks.len()).map(|_| None).collect();
    let mut started = vec![false; tasks.len()];
    let (sender, receiver) = mpsc::channel::<Message<R, E>>();
    let mut on_interrupt = Some(on_interrupt);
    std::thread::scope(|scope| {
        for _ in 0..lanes {
            let sender = sender.clone();
            let (next, stop, pool, exec) = (&next, &stop, &pool, &exec);
            scope.spawn(move || loop {
                if stop.load(Ordering::SeqCst) || interrupted.load(Ordering::SeqCst) {
                    break;
                }
                let index = next.fetch_add(1, Ordering::SeqCst);
                let Some(task) = tasks.get(index) else {
                    break;
                };
                let _ = sender.send(Message::Started(index));
                let start = Instant::now();
                let result = pool.install(|| catch_unwind(AssertUnwindSafe(|| exec(task))));
                let ms = start.elapsed().as_secs_f64() * 1e3;
                let outcome = match result {
                    Ok(Ok(result)) => Outcome::Done { result, ms },
                    Ok(Err(error)) => Outcome::Failed { error, ms },
                    Err(panic) => Outcome::Failed {
                        error: E::from(format!(
                            "{}: internal error (a bug in bumpbake, please report it): {}",
                            task.origin,
                            panic_text(&*panic)
                        )),
                        ms,
                    },
                };
                if matches!(outcome, Outcome::Failed { .. }) && schedule.fail_fast {
                    stop.store(true, Ordering::SeqCst);
                }
                let _ = sender.send(Message::Finished(index, outcome));
            });
        }
        drop(sender);
        loop {
            match receiver.recv_timeout(Duration::from_millis(50)) {
                Ok(Message::Started(index)) => {
                    started[index] = true;
                    on_event(Event::Started { index });
                }
                Ok(Message::Finished(index, outcome)) => {
                    on_event(Event::Finished {
                        index,
                        outcome: &outcome,
                    });
                    outcomes[index] = Some(outcome);
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
            if interrupted.load(Ordering::SeqCst) {
                if let Some(on_interrupt) = on_interrupt.take() {
                    let partial = finish(std::mem::take(&mut outcomes), &started);
                    match on_interrupt(partial) {}
                }
            }
        }
    });
    Ok(finish(outcomes, &started))
}

fn finish<R, E>(outcomes: Vec<Option<Outcome<R, E>>>, started: &[bool]) -> Vec<Outcome<R, E>> {
    outcomes
        .into_iter()
        .zip(started)
        .map(|(outcome, &started)| match outcome {
            Some(outcome) => outcome,
            None if started => Outcome::Interrupted,
            None => Outcome::NotRun,
        })
        .collect()
}

fn panic_text(panic: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = panic.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = panic.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic".to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    fn tasks(n: usize) -> Vec<Task<usize>> {
        (0..n)
            .map(|i| Task {
                origin: format!("task {i}"),
                inputs: vec![],
                outputs: vec![],
                key: String::new(),
                work: i,
            })
            .collect()
    }

    fn never(_: Vec<Outcome<usize>>) -> Infallible {
        panic!("not interrupted")
    }

    #[test]
    fn outcomes_come_back_in_task_order_and_panics_are_failures() {
        let schedule = Schedule {
            jobs: 3,
            threads: 2,
            fail_fast: false,
        };
        let stop = AtomicBool::new(false);
        let out = run(
            &tasks(20),
            &schedule,
            &stop,
            |_| {},
            never,
            |t| match t.work {
                7 => Err("seven".into()),
                9 => panic!("nine"),
                w => Ok(w * 10),
            },
        )
        .unwrap();
        for (i, o) in out.iter().enumerate() {
            match (i, o) {
                (7, Outcome::Failed { error, .. }) => assert_eq!(error, "seven"),
                (9, Outcome::Failed { error, .. }) => assert!(error.contains("nine")),
                (_, Outcome::Done { result, .. }) => assert_eq!(*result, i * 10),
                _ => panic!("task {i}: {o:?}"),
            }
        }
    }

    #[test]
    fn the_pool_bounds_the_threads_that_compute() {
        // Four lanes, two workers: never more than two tasks compute at once.
        let schedule = Schedule {
            jobs: 4,
            threads: 2,
            fail_fast: false,
        };
        let (now, most) = (AtomicUsize::new(0), AtomicUsize::new(0));
        let stop = AtomicBool::new(false);
        run(
            &tasks(16),
            &schedule,
            &stop,
            |_| {},
            never,
            |_| {
                let n = now.fetch_add(1, Ordering::SeqCst) + 1;
                most.fetch_max(n, Ordering::SeqCst);
                std::thread::sleep(Duration::from_millis(5));
                now.fetch_sub(1, Ordering::SeqCst);
                Ok(0)
            },
        )
        .unwrap();
        assert!(most.load(Ordering::SeqCst) <= 2);
    }

    #[test]
    fn fail_fast_starts_nothing_after_a_failure() {
        let schedule = Schedule {
            jobs: 1,
            threads: 1,
            fail_fast: true,
        };
        let stop = AtomicBool::new(false);
        let out = run(
            &tasks(5),
            &schedule,
            &stop,
            |_| {},
            never,
            |t| {
                if t.work == 1 {
                    Err("no".into())
                } else {
                    Ok(0)
                }
            },
        )
        .unwrap();
        assert!(matches!(out[0], Outcome::Done { .. }));
        assert!(matches!(out[1], Outcome::Failed { .. }));
        assert!(out[2..].iter().all(|o| matches!(o, Outcome::NotRun)));
    }
}
