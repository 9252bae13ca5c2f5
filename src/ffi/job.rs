//! Jobs: a generation running on a thread stdgen owns, polled from the caller's loop.
//!
//! [`JobCore`] is the state machine (queued -> running -> done / failed / cancelled), generic over what the
//! work produces so tests/ffi_jobs.rs can drive it without a GPU; `stdgen_job` wraps it for the C ABI.

use super::model::{input_views, stdgen_image, stdgen_model};
use super::{
    abi_struct, boundary, generate_options, handle, null, out_size, read_desc, share,
    stdgen_context, stdgen_generate_desc, stdgen_result, stdgen_status, write_out, Failure,
    HostProgress, STDGEN_JOB_PROGRESS_SIZE_V2, STDGEN_STATUS_CANCELLED, STDGEN_STATUS_INTERNAL,
    STDGEN_STATUS_NOT_READY, STDGEN_STATUS_OK, STDGEN_STATUS_OUT_OF_MEMORY, STDGEN_STATUS_TIMEOUT,
};
use crate::pipeline;
use crate::Error;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// `stdgen_job_progress.state`: submitted, its thread has not started the work yet.
pub const STDGEN_JOB_QUEUED: u32 = 1;
/// Running.
pub const STDGEN_JOB_RUNNING: u32 = 2;
/// Finished with a result (`stdgen_job_take_result` hands it out).
pub const STDGEN_JOB_DONE: u32 = 3;
/// Finished with an error (`stdgen_job_progress.status`; `stdgen_job_take_result` gives its message).
pub const STDGEN_JOB_FAILED: u32 = 4;
/// Stopped by `stdgen_job_cancel` / `_destroy` / `_release` (or the progress callback) before it finished.
pub const STDGEN_JOB_CANCELLED: u32 = 5;

/// `stdgen_job_wait`: no timeout.
pub const STDGEN_WAIT_FOREVER: u32 = u32::MAX;

/// A job's state as `stdgen_job_poll` reports it.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// `STDGEN_JOB_*`.
    pub state: u32,
    /// `STDGEN_STAGE_*` of the last progress report, 0 before the first.
    pub stage: u32,
    /// Fraction of that stage done.
    pub fraction: f32,
    /// `STDGEN_STATUS_OK` until the job ends, then its final status.
    pub status: stdgen_status,
}

struct State<T> {
    snap: Snapshot,
    /// The work's outcome once finished; `Ok(None)` once the result was taken.
    outcome: Option<Result<Option<T>, Failure>>,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    finished: Condvar,
    cancel: AtomicBool,
}

impl<T> Shared<T> {
    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panic while holding the lock cannot leave the state inconsistent (plain field writes).
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// What the work sees of its job: report progress, learn about cancellation.
#[doc(hidden)]
pub struct Reporter<'a, T>(&'a Shared<T>);

impl<T> Reporter<'_, T> {
    /// Records progress; false once the job is cancelled (the work should then stop with
    /// `STDGEN_STATUS_CANCELLED`).
    pub fn report(&self, stage: u32, fraction: f32) -> bool {
        let mut s = self.0.lock();
        s.snap.stage = stage;
        s.snap.fraction = fraction;
        !self.0.cancel.load(Ordering::SeqCst)
    }
}

/// Job threads that have not ended yet, released ones included (`stdgen_job_threads`).
static LIVE_THREADS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// The message of a job stopped by `stdgen_job_cancel` / `stdgen_job_destroy` / `stdgen_job_release`
/// (rather than by the caller's progress callback, whose stop keeps [`Error::Cancelled`]'s message).
pub const CANCELLED_BY_CALLER: &str =
    "cancelled by stdgen_job_cancel (or stdgen_job_destroy / stdgen_job_release)";

/// The number of job threads still running, released jobs' included.
#[doc(hidden)]
pub fn live_job_threads() -> u32 {
    LIVE_THREADS.load(Ordering::SeqCst)
}

/// Counts a job thread from its start to its end (also when the work panics past the catch).
struct LiveThread;

impl LiveThread {
    fn start() -> LiveThread {
        LIVE_THREADS.fetch_add(1, Ordering::SeqCst);
        LiveThread
    }
}

impl Drop for LiveThread {
    fn drop(&mut self) {
        LIVE_THREADS.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A unit of work on its own thread, with the job state machine. Dropping it cancels and joins;
/// [`JobCore::release`] cancels without waiting.
#[doc(hidden)]
pub struct JobCore<T: Send + 'static> {
    shared: Arc<Shared<T>>,
    thread: Mutex<Option<JoinHandle<()>>>,
    thread_id: std::thread::ThreadId,
}

impl<T: Send + 'static> JobCore<T> {
    /// Starts `work` on a new thread. The job is queued until the thread runs it; a job cancelled
    /// before that never runs `work`.
    pub fn spawn(
        work: impl FnOnce(&Reporter<'_, T>) -> Result<T, Failure> + Send + 'static,
    ) -> Result<Self, Failure> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                snap: Snapshot {
                    state: STDGEN_JOB_QUEUED,
                    stage: 0,
                    fraction: 0.0,
                    status: STDGEN_STATUS_OK,
                },
                outcome: None,
            }),
            finished: Condvar::new(),
            cancel: AtomicBool::new(false),
        });
        let s = shared.clone();
        let live = LiveThread::start();
        let thread = std::thread::Builder::new()
            .name("stdgen-job".into())
            .spawn(move || {
                let _live = live;
                let outcome = {
                    let mut st = s.lock();
                    if s.cancel.load(Ordering::SeqCst) {
                        None
                    } else {
                        st.snap.state = STDGEN_JOB_RUNNING;
                        Some(())
                    }
                }
                .map(|()| {
                    catch_unwind(AssertUnwindSafe(|| work(&Reporter(&s)))).unwrap_or_else(|p| {
                        let what = p
                            .downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| p.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "unknown panic".into());
                        Err(Failure(
                            STDGEN_STATUS_INTERNAL,
                            format!("internal error (panic in a job): {what}"),
                        ))
                    })
                })
                .unwrap_or_else(|| Err(Error::Cancelled.into()));
                // A stop the caller asked for through the job says so (the work only sees "stop").
                let outcome = match outcome {
                    Err(Failure(STDGEN_STATUS_CANCELLED, _)) if s.cancel.load(Ordering::SeqCst) => {
                        Err(Failure(STDGEN_STATUS_CANCELLED, CANCELLED_BY_CALLER.into()))
                    }
                    other => other,
                };
                let mut st = s.lock();
                let (state, status) = match &outcome {
                    Ok(_) => (STDGEN_JOB_DONE, STDGEN_STATUS_OK),
                    Err(Failure(STDGEN_STATUS_CANCELLED, _)) => {
                        (STDGEN_JOB_CANCELLED, STDGEN_STATUS_CANCELLED)
                    }
                    Err(Failure(status, _)) => (STDGEN_JOB_FAILED, *status),
                };
                st.snap.state = state;
                st.snap.status = status;
                st.outcome = Some(outcome.map(Some));
                drop(st);
                s.finished.notify_all();
            })
            .map_err(|e| {
                Failure(
                    STDGEN_STATUS_OUT_OF_MEMORY,
                    format!("could not start a job thread: {e}"),
                )
            })?;
        Ok(JobCore {
            shared,
            thread_id: thread.thread().id(),
            thread: Mutex::new(Some(thread)),
        })
    }

    /// Whether the caller is the job's own thread (e.g. inside its progress callback), where waiting for
    /// the job could never end.
    pub fn on_own_thread(&self) -> bool {
        std::thread::current().id() == self.thread_id
    }

    /// The current state; never blocks on the work (only on a lock held for field writes).
    pub fn poll(&self) -> Snapshot {
        self.shared.lock().snap
    }

    /// Waits until the job has finished (done, failed or cancelled) or `timeout` passed (`None`: no
    /// limit). True when it has finished.
    pub fn wait(&self, timeout: Option<Duration>) -> bool {
        let deadline = timeout.map(|t| Instant::now() + t);
        let mut st = self.shared.lock();
        while st.outcome.is_none() {
            st = match deadline {
                None => self
                    .shared
                    .finished
                    .wait(st)
                    .unwrap_or_else(|e| e.into_inner()),
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return false;
                    }
                    self.shared
                        .finished
                        .wait_timeout(st, d - now)
                        .unwrap_or_else(|e| e.into_inner())
                        .0
                }
            };
        }
        true
    }

    /// Asks the work to stop at its next progress report (or not to start). A job that finishes before
    /// then stays done.
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::SeqCst);
    }

    /// The result of a finished job (once), or the job's failure (every time); `STDGEN_STATUS_NOT_READY`
    /// while it runs or after the result was taken.
    pub fn take(&self) -> Result<T, Failure> {
        let mut st = self.shared.lock();
        match st.outcome.as_mut() {
            None => Err(Failure(
                STDGEN_STATUS_NOT_READY,
                format!(
                    "the job has not finished (state {})",
                    state_name(st.snap.state)
                ),
            )),
            Some(Err(f)) => Err(f.clone()),
            Some(Ok(r)) => r.take().ok_or_else(|| {
                Failure(
                    STDGEN_STATUS_NOT_READY,
                    "the job's result was already taken".into(),
                )
            }),
        }
    }
}

impl<T: Send + 'static> JobCore<T> {
    /// Cancels the job and lets go of it without waiting: its thread stops at its next progress point and
    /// ends by itself, dropping the work (and what it holds) there.
    pub fn release(mut self) {
        self.cancel();
        // Dropping the handle detaches the thread; with no handle left, `drop` does not join.
        drop(
            self.thread
                .get_mut()
                .unwrap_or_else(|e| e.into_inner())
                .take(),
        );
    }
}

impl<T: Send + 'static> Drop for JobCore<T> {
    fn drop(&mut self) {
        self.cancel();
        let thread = self
            .thread
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        // On the job's own thread (destroyed from its progress callback) joining would never end: the
        // thread then finishes by itself, cancelled, holding what it needs.
        if let Some(t) = thread.filter(|_| !self.on_own_thread()) {
            // The work's panics are caught inside the thread; nothing to report here.
            let _ = t.join();
        }
    }
}

/// The name of a `STDGEN_JOB_*` state.
#[doc(hidden)]
pub fn state_name(state: u32) -> &'static str {
    match state {
        STDGEN_JOB_QUEUED => "queued",
        STDGEN_JOB_RUNNING => "running",
        STDGEN_JOB_DONE => "done",
        STDGEN_JOB_FAILED => "failed",
        STDGEN_JOB_CANCELLED => "cancelled",
        _ => "unknown",
    }
}

/// A generation running on a thread stdgen owns. Opaque.
pub struct stdgen_job {
    core: JobCore<stdgen_result>,
}

/// What `stdgen_job_poll` reports.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_job_progress {
    /// Set by the caller to `sizeof(stdgen_job_progress)` (at least `STDGEN_JOB_PROGRESS_SIZE_V2`);
    /// stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// `STDGEN_JOB_*`.
    pub state: u32,
    /// `STDGEN_STAGE_*` of the last progress report (0 before the first).
    pub stage: u32,
    /// Fraction of that stage done, in [0, 1].
    pub fraction: f32,
    /// `STDGEN_STATUS_OK` while queued, running or done; the final status when failed or cancelled.
    pub status: stdgen_status,
    /// Zero.
    pub reserved: u32,
}
abi_struct!(stdgen_job_progress, STDGEN_JOB_PROGRESS_SIZE_V2, reserved: u32);

/// Starts `work` on a job thread; `*out` gets the job.
pub(crate) fn submit(
    out: *mut *mut stdgen_job,
    work: impl FnOnce(&Reporter<'_, stdgen_result>) -> Result<stdgen_result, Failure> + Send + 'static,
) -> Result<(), Failure> {
    let core = JobCore::spawn(work)?;
    // SAFETY: the callers checked out is non-NULL.
    unsafe { *out = Box::into_raw(Box::new(stdgen_job { core })) };
    Ok(())
}

/// Starts `stdgen_generate_reference(ctx, desc)` as a job and returns at once with `*job`. The descriptor
/// is checked now (its errors are returned here, nothing is started); its progress callback, if any, is
/// called on the job's thread and may cancel too. The job holds its own reference to `ctx`.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, OVER_BUDGET, OUT_OF_MEMORY, INTERNAL.
/// Thread-safe: several jobs may run at once on one context.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_submit_reference(
    ctx: *const stdgen_context,
    desc: *const stdgen_generate_desc,
    job: *mut *mut stdgen_job,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        unsafe { handle(ctx, "ctx") }?;
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "desc") }?;
        if job.is_null() {
            return Err(null("job"));
        }
        let opts = generate_options(&d)?;
        let host = HostProgress::new(&d);
        // SAFETY: ctx is a live handle.
        let ctx = unsafe { share(ctx) };
        submit(job, move |rep| {
            let c = pipeline::generate_reference(&ctx.gpu, &opts, &mut |s, f| {
                rep.report(super::stage_code(s), f) && host.report(s, f)
            })?;
            Ok(stdgen_result::new(c))
        })
    })
}

/// Starts `stdgen_generate_from_images(ctx, model, views, view_count, desc)` as a job and returns at once
/// with `*job`. The views are checked and converted now (the caller's pixels may be freed on return), and
/// so is the descriptor; its progress callback, if any, is called on the job's thread. The job holds its
/// own references to `ctx` and `model`.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, OVER_BUDGET, OUT_OF_MEMORY, INTERNAL.
/// Thread-safe: several jobs may run at once on one context and one model.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_submit_images(
    ctx: *const stdgen_context,
    model: *const stdgen_model,
    views: *const stdgen_image,
    view_count: u32,
    desc: *const stdgen_generate_desc,
    job: *mut *mut stdgen_job,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        unsafe { handle(ctx, "ctx") }?;
        // SAFETY: per the header.
        let m = unsafe { handle(model, "model") }?;
        if views.is_null() {
            return Err(null("views"));
        }
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "desc") }?;
        if job.is_null() {
            return Err(null("job"));
        }
        // SAFETY: per the header.
        let images = unsafe { input_views(&m.model, views, view_count) }?;
        let opts = generate_options(&d)?;
        let host = HostProgress::new(&d);
        // SAFETY: live handles.
        let (ctx, model) = unsafe { (share(ctx), share(model)) };
        submit(job, move |rep| {
            let c = pipeline::generate_from_views(
                &ctx.gpu,
                &model.model,
                &images,
                &opts,
                &mut |s, f| rep.report(super::stage_code(s), f) && host.report(s, f),
            )?;
            Ok(stdgen_result::new(c))
        })
    })
}

/// Writes the job's state, stage and fraction to `*progress` (whose `struct_size` the caller set). Never
/// blocks on the work: call it from a game loop.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INTERNAL.
/// Thread-safe: any threads may poll, wait on and cancel one job at once.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_poll(
    job: *const stdgen_job,
    progress: *mut stdgen_job_progress,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let j = unsafe { handle(job, "job") }?;
        // SAFETY: per the header.
        let n = unsafe { out_size(progress, "progress") }?;
        let s = j.core.poll();
        let p = stdgen_job_progress {
            struct_size: 0,
            state: s.state,
            stage: s.stage,
            fraction: s.fraction,
            status: s.status,
            reserved: 0,
        };
        // SAFETY: progress holds n bytes.
        unsafe { write_out(progress, p, n) };
        Ok(())
    })
}

/// Blocks until the job has finished (done, failed or cancelled) or `timeout_ms` milliseconds passed
/// (`STDGEN_WAIT_FOREVER`: no limit; 0: just check). Returns OK when it has finished (whatever its
/// outcome: see `stdgen_job_take_result`), `STDGEN_STATUS_TIMEOUT` otherwise.
///
/// Statuses: OK, TIMEOUT, NULL_POINTER, INVALID_ARGUMENT (called with a timeout from the job's own progress
/// callback), INTERNAL.
/// Thread-safe: any threads may poll, wait on and cancel one job at once.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_wait(job: *const stdgen_job, timeout_ms: u32) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let j = unsafe { handle(job, "job") }?;
        if j.core.on_own_thread() && timeout_ms != 0 {
            return Err(Failure(
                super::STDGEN_STATUS_INVALID_ARGUMENT,
                "stdgen_job_wait was called on the job's own thread (from its progress callback): it would wait for itself forever".into(),
            ));
        }
        let timeout =
            (timeout_ms != STDGEN_WAIT_FOREVER).then(|| Duration::from_millis(timeout_ms as u64));
        if j.core.wait(timeout) {
            Ok(())
        } else {
            Err(Failure(
                STDGEN_STATUS_TIMEOUT,
                format!(
                    "the job did not finish within {timeout_ms} ms (state {})",
                    state_name(j.core.poll().state)
                ),
            ))
        }
    })
}

/// Asks the job to stop; returns at once. It stops at its next progress point (between GPU submissions)
/// and then reports `STDGEN_JOB_CANCELLED`; a job that finished first stays done.
///
/// Statuses: OK, NULL_POINTER, INTERNAL.
/// Thread-safe: any threads may poll, wait on and cancel one job at once.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_cancel(job: *const stdgen_job) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        unsafe { handle(job, "job") }?.core.cancel();
        Ok(())
    })
}

/// Hands out the result of a done job as a new `stdgen_result` (once; destroy it as any result). For a
/// failed or cancelled job returns the job's status and sets the calling thread's last error message to
/// the job's. Writes `*result` only on success.
///
/// Statuses: OK, NOT_READY (still running, or the result was already taken), NULL_POINTER, CANCELLED,
/// and for a failed job its status (OVER_BUDGET, OUT_OF_MEMORY, DEVICE_ERROR, DEVICE_LOST, INTERNAL).
/// Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_take_result(
    job: *const stdgen_job,
    result: *mut *mut stdgen_result,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let j = unsafe { handle(job, "job") }?;
        if result.is_null() {
            return Err(null("result"));
        }
        let r = j.core.take()?;
        // SAFETY: result is non-NULL.
        unsafe { *result = Arc::into_raw(Arc::new(r)) as *mut stdgen_result };
        Ok(())
    })
}

/// Destroys a job; NULL does nothing. A job still running is cancelled and joined first (this blocks until
/// its next progress point). A result already taken stays valid.
///
/// Returns no status. No other thread may be using the job. From the job's own progress callback it
/// cancels without waiting (the job's thread ends by itself).
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_destroy(job: *mut stdgen_job) {
    let _ = boundary(|| {
        if !job.is_null() {
            // SAFETY: job came from stdgen_job_submit_* and is destroyed once.
            drop(unsafe { Box::from_raw(job) });
        }
        Ok(())
    });
}

/// Cancels a job and lets go of it at once, without waiting for it to stop (`stdgen_job_destroy` waits
/// until the job's next progress point, which can be seconds into a long stage); NULL does nothing. The
/// job's thread stops at its next progress point and then frees what it holds (its references to the
/// context and model included) by itself. A result already taken stays valid. Before unloading libstdgen,
/// wait until `stdgen_job_threads` reports 0.
///
/// Returns no status. No other thread may be using the job.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_release(job: *mut stdgen_job) {
    let _ = boundary(|| {
        if !job.is_null() {
            // SAFETY: job came from stdgen_job_submit_* and is destroyed (released) once.
            unsafe { Box::from_raw(job) }.core.release();
        }
        Ok(())
    });
}

/// Writes the number of job threads that have not ended yet, released jobs' included, to `*count`
/// (0 means no stdgen job thread is running: libstdgen may be unloaded once every handle is destroyed).
///
/// Statuses: OK, NULL_POINTER.
/// Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_job_threads(count: *mut u32) -> stdgen_status {
    boundary(|| {
        if count.is_null() {
            return Err(null("count"));
        }
        // SAFETY: count is non-NULL.
        unsafe { *count = live_job_threads() };
        Ok(())
    })
}

const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<stdgen_job>();
};
