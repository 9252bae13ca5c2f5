//! The job state machine behind `stdgen_job_*` (src/ffi/job.rs `JobCore`), driven with plain closures so
//! every transition is forced rather than hoped for: queued/running -> done, failed, cancelled; progress as
//! reported; take once; wait with and without a timeout; cancel honoured at the next progress report and
//! ignored by a job that finishes first; a panic in the work becomes a failure; dropping a running job
//! cancels and joins it. (tests/c/jobs.c runs real generations through the C functions.)

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use stdgen::ffi::{
    live_job_threads, Failure, JobCore, Snapshot, CANCELLED_BY_CALLER, STDGEN_JOB_CANCELLED,
    STDGEN_JOB_DONE, STDGEN_JOB_FAILED, STDGEN_JOB_QUEUED, STDGEN_JOB_RUNNING,
    STDGEN_STATUS_CANCELLED, STDGEN_STATUS_INTERNAL, STDGEN_STATUS_NOT_READY, STDGEN_STATUS_OK,
    STDGEN_STATUS_OVER_BUDGET,
};

const LONG: Duration = Duration::from_secs(20);

/// Polls until `f(snapshot)` holds (or fails after 20 s).
fn poll_until<T: Send + 'static>(job: &JobCore<T>, f: impl Fn(&Snapshot) -> bool) -> Snapshot {
    let t0 = Instant::now();
    loop {
        let s = job.poll();
        if f(&s) {
            return s;
        }
        assert!(t0.elapsed() < LONG, "condition never held; last {s:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn a_job_runs_reports_progress_and_hands_out_its_result_once() {
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let (reported_tx, reported_rx) = mpsc::channel::<()>();
    let job = JobCore::spawn(move |rep| {
        assert!(rep.report(2, 0.25));
        reported_tx.send(()).unwrap();
        go_rx.recv().unwrap();
        assert!(rep.report(4, 1.0));
        Ok(42u32)
    })
    .unwrap();
    let first = job.poll();
    assert!(
        first.state == STDGEN_JOB_QUEUED || first.state == STDGEN_JOB_RUNNING,
        "{first:?}"
    );
    assert_eq!(first.status, STDGEN_STATUS_OK);
    reported_rx.recv_timeout(LONG).unwrap();
    let s = job.poll();
    assert_eq!(
        (s.state, s.stage, s.fraction),
        (STDGEN_JOB_RUNNING, 2, 0.25)
    );
    let e = job.take().unwrap_err();
    assert_eq!(e.0, STDGEN_STATUS_NOT_READY);
    assert!(e.1.contains("has not finished (state running)"), "{}", e.1);
    assert!(
        !job.wait(Some(Duration::from_millis(20))),
        "wait did not time out"
    );
    go_tx.send(()).unwrap();
    assert!(job.wait(None));
    let s = job.poll();
    assert_eq!(
        (s.state, s.stage, s.fraction, s.status),
        (STDGEN_JOB_DONE, 4, 1.0, STDGEN_STATUS_OK)
    );
    assert!(
        job.wait(Some(Duration::ZERO)),
        "a finished job waits at once"
    );
    assert_eq!(job.take(), Ok(42));
    let again = job.take().unwrap_err();
    assert_eq!(again.0, STDGEN_STATUS_NOT_READY);
    assert!(again.1.contains("already taken"), "{}", again.1);
}

#[test]
fn cancel_is_honoured_at_the_next_progress_report() {
    let (started_tx, started_rx) = mpsc::channel::<()>();
    let reports_after_cancel = Arc::new(AtomicBool::new(false));
    let flag = reports_after_cancel.clone();
    let job = JobCore::<u32>::spawn(move |rep| {
        started_tx.send(()).unwrap();
        let mut n = 0u32;
        while rep.report(3, (n % 100) as f32 / 100.0) {
            n += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
        flag.store(true, Ordering::SeqCst);
        Err(Failure(STDGEN_STATUS_CANCELLED, "cancelled".into()))
    })
    .unwrap();
    started_rx.recv_timeout(LONG).unwrap();
    poll_until(&job, |s| s.state == STDGEN_JOB_RUNNING && s.stage == 3);
    job.cancel();
    job.cancel(); // twice is harmless
    assert!(job.wait(Some(LONG)));
    assert!(reports_after_cancel.load(Ordering::SeqCst));
    let s = job.poll();
    assert_eq!(
        (s.state, s.status),
        (STDGEN_JOB_CANCELLED, STDGEN_STATUS_CANCELLED)
    );
    // The failure is reported every time it is asked for.
    for _ in 0..2 {
        assert_eq!(job.take().unwrap_err().0, STDGEN_STATUS_CANCELLED);
    }
}

#[test]
fn a_job_that_finishes_before_seeing_the_cancel_stays_done() {
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let job = JobCore::spawn(move |_rep| {
        go_rx.recv().unwrap();
        Ok("made it")
    })
    .unwrap();
    poll_until(&job, |s| s.state == STDGEN_JOB_RUNNING);
    job.cancel();
    go_tx.send(()).unwrap();
    assert!(job.wait(Some(LONG)));
    assert_eq!(job.poll().state, STDGEN_JOB_DONE);
    assert_eq!(job.take(), Ok("made it"));
}

#[test]
fn failures_and_panics_end_the_job_as_failed_with_their_status() {
    let job = JobCore::<u32>::spawn(|rep| {
        rep.report(2, 0.5);
        Err(Failure(
            STDGEN_STATUS_OVER_BUDGET,
            "over budget: 7 bytes".into(),
        ))
    })
    .unwrap();
    assert!(job.wait(Some(LONG)));
    let s = job.poll();
    assert_eq!(
        (s.state, s.status, s.stage),
        (STDGEN_JOB_FAILED, STDGEN_STATUS_OVER_BUDGET, 2)
    );
    assert_eq!(
        job.take().unwrap_err(),
        Failure(STDGEN_STATUS_OVER_BUDGET, "over budget: 7 bytes".into())
    );

    let job = JobCore::<u32>::spawn(|_| panic!("index 9 out of range")).unwrap();
    assert!(job.wait(Some(LONG)));
    let s = job.poll();
    assert_eq!(
        (s.state, s.status),
        (STDGEN_JOB_FAILED, STDGEN_STATUS_INTERNAL)
    );
    let e = job.take().unwrap_err();
    assert!(
        e.1.contains("panic") && e.1.contains("index 9 out of range"),
        "{}",
        e.1
    );
}

#[test]
fn dropping_a_running_job_cancels_and_joins_it() {
    let ended = Arc::new(AtomicBool::new(false));
    let flag = ended.clone();
    let job = JobCore::<u32>::spawn(move |rep| {
        while rep.report(1, 0.0) {
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_millis(30)); // the join must wait for this
        flag.store(true, Ordering::SeqCst);
        Err(Failure(STDGEN_STATUS_CANCELLED, "cancelled".into()))
    })
    .unwrap();
    poll_until(&job, |s| s.state == STDGEN_JOB_RUNNING);
    drop(job);
    assert!(
        ended.load(Ordering::SeqCst),
        "drop returned before the work ended"
    );
}

#[test]
fn many_jobs_run_at_once() {
    // Eight jobs that each wait for all eight to be running: only concurrent jobs can finish.
    let n = 8;
    let barrier = Arc::new(std::sync::Barrier::new(n));
    let jobs: Vec<_> = (0..n)
        .map(|i| {
            let b = barrier.clone();
            JobCore::spawn(move |_| {
                b.wait();
                Ok(i)
            })
            .unwrap()
        })
        .collect();
    for (i, j) in jobs.iter().enumerate() {
        assert!(j.wait(Some(LONG)), "job {i} did not finish");
        assert_eq!(j.take(), Ok(i));
    }
}

#[test]
fn the_job_knows_its_own_thread() {
    let (tx, rx) = mpsc::channel::<bool>();
    let job = Arc::new(std::sync::Mutex::new(None::<Arc<JobCore<u32>>>));
    let slot = job.clone();
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let core = Arc::new(
        JobCore::spawn(move |_| {
            go_rx.recv().unwrap();
            let me = slot.lock().unwrap().clone().unwrap();
            tx.send(me.on_own_thread()).unwrap();
            Ok(1)
        })
        .unwrap(),
    );
    *job.lock().unwrap() = Some(core.clone());
    assert!(!core.on_own_thread());
    go_tx.send(()).unwrap();
    assert!(
        rx.recv_timeout(LONG).unwrap(),
        "the work's thread is the job's own"
    );
    assert!(core.wait(Some(LONG)));
    job.lock().unwrap().take();
}

#[test]
fn a_cancelled_job_says_who_stopped_it() {
    // Cancelled through the job: the message names stdgen_job_cancel, whatever the work said.
    let job = JobCore::<u32>::spawn(move |rep| {
        while rep.report(2, 0.5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        Err(stdgen::Error::Cancelled.into())
    })
    .unwrap();
    poll_until(&job, |s| s.state == STDGEN_JOB_RUNNING);
    job.cancel();
    assert!(job.wait(Some(LONG)));
    let f = job.take().unwrap_err();
    assert_eq!(
        (f.0, f.1.as_str()),
        (STDGEN_STATUS_CANCELLED, CANCELLED_BY_CALLER)
    );
    // Stopped by the caller's own progress callback (the job was not cancelled): its message stays.
    let job = JobCore::<u32>::spawn(move |_rep| Err(stdgen::Error::Cancelled.into())).unwrap();
    assert!(job.wait(Some(LONG)));
    let f = job.take().unwrap_err();
    assert_eq!(f.0, STDGEN_STATUS_CANCELLED);
    assert!(f.1.contains("progress callback"), "{}", f.1);
}

#[test]
fn releasing_a_running_job_returns_at_once_and_its_thread_ends_by_itself() {
    let ended = Arc::new(AtomicBool::new(false));
    let flag = ended.clone();
    let job = JobCore::<u32>::spawn(move |rep| {
        while rep.report(1, 0.0) {
            std::thread::sleep(Duration::from_millis(1));
        }
        // A long stretch without a progress point: release must not wait for it.
        std::thread::sleep(Duration::from_millis(400));
        flag.store(true, Ordering::SeqCst);
        Err(Failure(STDGEN_STATUS_CANCELLED, "cancelled".into()))
    })
    .unwrap();
    poll_until(&job, |s| s.state == STDGEN_JOB_RUNNING);
    let t0 = Instant::now();
    job.release();
    let took = t0.elapsed();
    assert!(took < Duration::from_millis(200), "release took {took:?}");
    assert!(
        !ended.load(Ordering::SeqCst),
        "the work ended before release returned"
    );
    // Its thread is still counted until it ends (other tests' threads may be counted too).
    assert!(live_job_threads() >= 1);
    let t0 = Instant::now();
    while !ended.load(Ordering::SeqCst) {
        assert!(t0.elapsed() < LONG, "the released job's work never ended");
        std::thread::sleep(Duration::from_millis(5));
    }
}
