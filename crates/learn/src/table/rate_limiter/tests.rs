//! The limiter's waits, its order and its cancellation, with real threads and a tokio runtime.

use super::*;
use std::sync::Arc;

#[test]
fn rejects_parameters_that_would_deadlock() {
    assert!(RateLimiter::new(1.0, 64, 0.4).is_err());
    assert!(RateLimiter::new(0.0, 64, 1000.0).is_err());
    assert!(RateLimiter::new(1.0, 0, 1000.0).is_err());
    assert!(RateLimiter::new(1.0, 64, f64::NAN).is_err());
    assert!(RateLimiter::new(1.0, 64, 0.5).is_ok());
}

#[test]
fn lockstep_steps_pay_for_samples_from_min_size_on_carrying_the_fraction() {
    let limiter = RateLimiter::lockstep(0.25, 4).unwrap();
    assert!(limiter.is_lockstep() && RateLimiter::lockstep(0.0, 4).is_err());
    // Not ready: the inserts count, no credit builds up.
    assert_eq!((0..3).map(|_| limiter.pay(1, false)).sum::<u64>(), 0);
    assert_eq!(limiter.state(), RateLimiterState { inserts: 3, samples: 0, credit: 0.0 });
    let due: Vec<u64> = (0..8).map(|_| limiter.pay(1, true)).collect();
    assert_eq!(due, [0, 0, 0, 1, 0, 0, 0, 1]);
    // A batch pays for all its steps at once, the fraction carried to the next.
    assert_eq!(limiter.pay(6, true), 1);
    assert_eq!(limiter.state(), RateLimiterState { inserts: 17, samples: 3, credit: 0.5 });
    assert!(limiter.describe().starts_with("lockstep: inserts 17 samples 3"), "{}", limiter.describe());
}

#[test]
fn sampling_waits_for_min_size_then_keeps_the_ratio() {
    let limiter = RateLimiter::new(1.0, 4, 8.0).unwrap();
    assert!(!limiter.can_sample());
    assert_eq!(limiter.await_and_finalize_sample(Duration::from_millis(10)), Err(RateLimitError::DeadlineExceeded));
    let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
    rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_secs(1))).unwrap();
    // diff = 4, min_diff = −4: 8 samples are allowed (diff may go to −4), the 9th waits.
    for _ in 0..8 {
        limiter.await_and_finalize_sample(Duration::from_millis(10)).unwrap();
    }
    assert!(!limiter.can_sample());
    assert_eq!(limiter.state(), RateLimiterState { inserts: 4, samples: 8, credit: 0.0 });
}

#[test]
fn inserting_waits_for_sampling_and_cancel_wakes_everyone() {
    let limiter = Arc::new(RateLimiter::new(1.0, 1, 4.0).unwrap());
    let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
    // max_diff = 5: inserts of 4 at diff 0 and 4 pass; diff 8 > 5 blocks.
    rt.block_on(async {
        limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
        limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
        assert!(!limiter.can_insert());
        assert_eq!(
            limiter.await_and_finalize_insert(4, Duration::from_millis(20)).await,
            Err(RateLimitError::DeadlineExceeded)
        );
    });
    // A sampler thread makes room; the waiting insert then goes through.
    let sampler = {
        let limiter = limiter.clone();
        std::thread::spawn(move || {
            for _ in 0..3 {
                limiter.await_and_finalize_sample(Duration::from_secs(1)).unwrap();
            }
        })
    };
    rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_secs(5))).unwrap();
    sampler.join().unwrap();
    let waiter = {
        let limiter = limiter.clone();
        std::thread::spawn(move || {
            // Drain what is allowed, then wait until cancelled.
            loop {
                match limiter.await_and_finalize_sample(Duration::from_secs(30)) {
                    Ok(()) => continue,
                    Err(e) => return e,
                }
            }
        })
    };
    std::thread::sleep(Duration::from_millis(50));
    limiter.cancel();
    assert_eq!(waiter.join().unwrap(), RateLimitError::Cancelled);
    assert_eq!(
        rt.block_on(limiter.await_and_finalize_insert(1, Duration::from_secs(1))),
        Err(RateLimitError::Cancelled)
    );
}

#[test]
fn inserts_that_wait_are_admitted_in_the_order_they_came() {
    let limiter = Arc::new(RateLimiter::new(1.0, 1, 4.0).unwrap());
    let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
    rt.block_on(async {
        limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
        limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
    });
    // diff 8 > max_diff 5: the first insert waits in the queue.
    let first = rt.spawn({
        let limiter = limiter.clone();
        async move { limiter.await_and_finalize_insert(4, Duration::from_secs(5)).await }
    });
    rt.block_on(async { tokio::time::sleep(Duration::from_millis(20)).await });
    // Room for one insert (diff 5), while the first has not run since.
    for _ in 0..3 {
        limiter.await_and_finalize_sample(Duration::from_secs(1)).unwrap();
    }
    // A later insert, polled before the first wakes, does not take its place.
    let later = rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_millis(100)));
    assert_eq!(later, Err(RateLimitError::DeadlineExceeded));
    assert_eq!(rt.block_on(first).unwrap(), Ok(()));
    assert_eq!(limiter.state().inserts, 12);
}

#[test]
fn wait_stats_count_the_calls_that_waited_and_for_how_long() {
    let limiter = Arc::new(RateLimiter::new(1.0, 1, 4.0).unwrap());
    let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
    rt.block_on(async {
        limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
        limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
    });
    assert_eq!(limiter.wait_stats(), WaitStats::default(), "admitted at once: no waits");
    let sampler = {
        let limiter = limiter.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(200));
            for _ in 0..3 {
                limiter.await_and_finalize_sample(Duration::from_secs(1)).unwrap();
            }
        })
    };
    rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_secs(5))).unwrap();
    sampler.join().unwrap();
    let waits = limiter.wait_stats();
    assert_eq!((waits.insert_waits, waits.sample_waits), (1, 0));
    assert!(waits.insert_wait_seconds >= 0.15, "{waits:?}");
}

#[test]
fn concurrent_inserters_and_a_sampler_stay_within_the_stated_bound() {
    let limiter = Arc::new(RateLimiter::new(1.0, 64, 64.0).unwrap());
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let (limiter, done) = (limiter.clone(), done.clone());
        std::thread::spawn(move || {
            let mut samples = 0u64;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                if limiter.await_and_finalize_sample(Duration::from_millis(10)).is_ok() {
                    samples += 1;
                }
            }
            samples
        })
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let worst = rt.block_on(async {
        let inserters = (0..4).map(|_| {
            let limiter = limiter.clone();
            tokio::spawn(async move {
                let mut worst = f64::MIN;
                for _ in 0..200 {
                    limiter.await_and_finalize_insert(50, Duration::from_secs(10)).await.unwrap();
                    let s = limiter.state();
                    worst = worst.max(s.inserts as f64 - s.samples as f64);
                }
                worst
            })
        });
        let mut worst = f64::MIN;
        for inserter in inserters.collect::<Vec<_>>() {
            worst = worst.max(inserter.await.unwrap());
        }
        worst
    });
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let samples = sampler.join().unwrap();
    // max_diff = 64 + 64 = 128; a batch of 50 admitted at 128 takes diff to 178 at most.
    assert_eq!(limiter.upper_bound(), 178.0);
    assert!(worst <= limiter.upper_bound(), "diff reached {worst}");
    assert!(worst > 128.0 - 50.0, "the inserters ran ahead as far as allowed: {worst}");
    assert!(samples >= 40_000 - 178, "the sampler kept up: {samples}");
    assert!(limiter.describe().contains("at most 178"), "{}", limiter.describe());
}
