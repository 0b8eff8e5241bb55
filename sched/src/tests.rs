//! Scheduler tests without any network: readiness, priority, leases, fencing, junk staging, and
//! random interleavings that must always end in the same committed work.

use super::*;
use proptest::prelude::*;

const W: WorkerId = WorkerId(1);

#[test]
fn only_the_first_bucket_starts_ready() {
    let s: Scheduler<u32> = Scheduler::new(3, 2, 1000);
    assert_eq!(s.state(BucketId::new(0, 0)), Ok(BucketState::Ready));
    assert_eq!(s.state(BucketId::new(1, 0)), Ok(BucketState::Waiting));
    assert_eq!(s.ready_count(), 1);
}

#[test]
fn a_bucket_is_ready_only_when_left_and_upper_are_done() {
    let mut s: Scheduler<u32> = Scheduler::new(2, 2, 1000);
    let a = s.lease(W, 0).unwrap();
    assert_eq!(a.bucket, BucketId::new(0, 0));
    assert!(s.lease(W, 0).is_none(), "nothing else is ready yet");
    let c = s.complete(a.id).unwrap();
    assert_eq!(c.newly_ready, vec![BucketId::new(1, 0), BucketId::new(0, 1)]);
    let b10 = s.lease(W, 0).unwrap();
    let b01 = s.lease(W, 0).unwrap();
    // Priority i+j ties broken by row first: (1,0) before (0,1).
    assert_eq!((b10.bucket, b01.bucket), (BucketId::new(1, 0), BucketId::new(0, 1)));
    let c = s.complete(b10.id).unwrap();
    assert!(c.newly_ready.is_empty(), "(1,1) still waits for (0,1)");
    let c = s.complete(b01.id).unwrap();
    assert_eq!(c.newly_ready, vec![BucketId::new(1, 1)]);
    let last = s.lease(W, 0).unwrap();
    s.complete(last.id).unwrap();
    assert!(s.is_finished());
}

#[test]
fn ready_buckets_go_out_by_diagonal_priority() {
    let mut s: Scheduler<u32> = Scheduler::new(4, 4, 1000);
    let mut order = Vec::new();
    while let Some(l) = s.lease(W, 0) {
        order.push(l.bucket);
        s.complete(l.id).unwrap();
    }
    assert_eq!(order.len(), 16);
    assert!(order.windows(2).all(|w| w[0].i + w[0].j <= w[1].i + w[1].j));
}

#[test]
fn junk_is_staged_until_result_then_committed() {
    let mut s: Scheduler<&str> = Scheduler::new(2, 1, 1000);
    s.file(BucketId::new(0, 0), "prim").unwrap();
    let l = s.lease(W, 0).unwrap();
    assert_eq!(s.inbox(l.id).unwrap(), &["prim"]);
    s.stage(l.id, BucketId::new(1, 0), "junk").unwrap();
    assert_eq!(s.staged_len(l.id), Some(1));
    s.complete(l.id).unwrap();
    let l2 = s.lease(W, 0).unwrap();
    assert_eq!(s.inbox(l2.id).unwrap(), &["junk"]);
    assert_eq!(s.stats().junk_committed, 1);
}

#[test]
fn junk_may_not_flow_up_or_left_or_to_itself() {
    let mut s: Scheduler<u8> = Scheduler::new(3, 3, 1000);
    let a = s.lease(W, 0).unwrap();
    s.complete(a.id).unwrap();
    let b = s.lease(W, 0).unwrap(); // (1,0)
    assert_eq!(b.bucket, BucketId::new(1, 0));
    assert!(matches!(s.stage(b.id, BucketId::new(0, 1), 1), Err(SchedError::BadDestination { .. })));
    assert!(matches!(s.stage(b.id, BucketId::new(1, 0), 1), Err(SchedError::BadDestination { .. })));
    assert!(matches!(s.stage(b.id, BucketId::new(7, 0), 1), Err(SchedError::OutOfRange(..))));
    assert!(s.stage(b.id, BucketId::new(2, 2), 1).is_ok());
}

#[test]
fn revoked_lease_discards_junk_reissues_bucket_and_is_fenced() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 1, 1000);
    s.file(BucketId::new(0, 0), 7).unwrap();
    let l = s.lease(W, 0).unwrap();
    s.stage(l.id, BucketId::new(1, 0), 9).unwrap();
    assert_eq!(s.revoke(l.id), Ok(BucketId::new(0, 0)));
    // Late messages from the dead lease are refused.
    assert_eq!(s.stage(l.id, BucketId::new(1, 0), 9), Err(SchedError::StaleLease(l.id)));
    assert_eq!(s.complete(l.id).unwrap_err(), SchedError::StaleLease(l.id));
    assert_eq!(s.stats().fenced, 2);
    let l2 = s.lease(WorkerId(2), 0).unwrap();
    assert_eq!(l2.bucket, BucketId::new(0, 0));
    assert_ne!(l2.id, l.id);
    assert_eq!(s.inbox(l2.id).unwrap(), &[7], "the re-issued bucket gets its work again");
    s.complete(l2.id).unwrap();
    let l3 = s.lease(W, 0).unwrap();
    assert!(s.inbox(l3.id).unwrap().is_empty(), "discarded junk is not applied");
    assert_eq!(s.stats().junk_discarded, 1);
}

#[test]
fn leases_expire_without_heartbeat_and_heartbeat_extends_them() {
    let mut s: Scheduler<u8> = Scheduler::new(1, 2, 100);
    let l = s.lease(W, 0).unwrap();
    s.heartbeat(W, 90);
    assert!(s.expire(150).is_empty(), "heartbeat at 90 keeps it alive until 190");
    assert_eq!(s.expire(191), vec![(l.id, BucketId::new(0, 0), false)]);
    assert_eq!(s.state(BucketId::new(0, 0)), Ok(BucketState::Ready));
}

/// The master's driver sleeps until the next deadline instead of polling: that deadline must
/// follow grants, heartbeats and revocations, and nothing may expire before it.
#[test]
fn the_next_deadline_is_the_earliest_live_lease_and_nothing_expires_before_it() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 1, 100);
    assert_eq!(s.next_deadline_ms(), None);
    let a = s.lease(W, 10).unwrap();
    assert_eq!(s.next_deadline_ms(), Some(110));
    s.heartbeat(W, 50);
    assert_eq!(s.next_deadline_ms(), Some(150));
    let other = WorkerId(2);
    let b = s.lease_early(other, 60).unwrap();
    assert_eq!(s.next_deadline_ms(), Some(150), "b ends at 160");
    assert!(s.expire(150).is_empty(), "a deadline is expired only once passed");
    s.revoke(a.id).unwrap();
    assert_eq!(s.next_deadline_ms(), Some(160));
    assert_eq!(s.expire(161), vec![(b.id, b.bucket, false)]);
    assert_eq!(s.next_deadline_ms(), None);
}

/// A holder that heartbeats but never gets on with a final bucket (a wedged render thread) must
/// not hold the frame for ever: the lease is revoked at its progress deadline, and a bucket
/// revoked that way gets twice the time next, so one that is merely slow still finishes.
#[test]
fn a_final_lease_without_progress_is_revoked_despite_heartbeats_with_a_doubling_allowance() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 1, 100);
    s.set_stall_ttl(1000);
    let a = s.lease(W, 0).unwrap();
    let parked = s.lease_early(WorkerId(2), 0).unwrap();
    for t in (50..=1000).step_by(50) {
        s.heartbeat(W, t);
        s.heartbeat(WorkerId(2), t);
    }
    assert_eq!(s.next_deadline_ms(), Some(1000), "the progress deadline, before the heartbeat's 1100");
    s.progress(a.id, 400);
    assert!(s.expire(1001).is_empty(), "progress at 400 moves the deadline to 1400");
    for t in (1050..=1450).step_by(50) {
        s.heartbeat(W, t);
        s.heartbeat(WorkerId(2), t);
    }
    assert_eq!(s.expire(1401), vec![(a.id, a.bucket, true)], "an early lease is never stalled: it waits for its neighbours");
    assert_eq!(s.stats().leases_stalled, 1);
    assert_eq!(s.state(a.bucket), Ok(BucketState::Ready));
    let again = s.lease(WorkerId(3), 1401).unwrap();
    for t in (1450..=3400).step_by(50) {
        s.heartbeat(WorkerId(3), t);
        s.heartbeat(WorkerId(2), t);
    }
    assert!(s.expire(3400).is_empty(), "the second lease of that bucket has 2000 ms");
    assert_eq!(s.expire(3402), vec![(again.id, again.bucket, true)]);
    assert!(s.lease_info(parked.id).is_some());
}

#[test]
fn revoke_worker_reissues_all_its_buckets() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 2, 1000);
    let a = s.lease(W, 0).unwrap();
    s.complete(a.id).unwrap();
    let _b = s.lease(WorkerId(5), 0).unwrap();
    let _c = s.lease(WorkerId(5), 0).unwrap();
    assert_eq!(s.revoke_worker(WorkerId(5)).len(), 2);
    assert_eq!(s.live_leases(), 0);
    assert_eq!(s.ready_count(), 2);
}

#[test]
fn filing_into_a_leased_bucket_is_refused() {
    let mut s: Scheduler<u8> = Scheduler::new(1, 1, 1000);
    let _l = s.lease(W, 0).unwrap();
    assert_eq!(s.file(BucketId::new(0, 0), 1), Err(SchedError::Closed(BucketId::new(0, 0))));
}

#[derive(Clone, Debug)]
enum Step {
    Ask(u8),
    AskEarly(u8),
    Complete(u8),
    Forward(u8),
    Steal(u8, u8),
    Kill(u8),
    Expire,
}

fn step() -> impl Strategy<Value = Step> {
    prop_oneof![
        4 => (0u8..4).prop_map(Step::Ask),
        2 => (0u8..4).prop_map(Step::AskEarly),
        4 => (0u8..8).prop_map(Step::Complete),
        2 => (0u8..8).prop_map(Step::Forward),
        2 => (0u8..8, 0u8..4).prop_map(|(k, w)| Step::Steal(k, w)),
        1 => (0u8..4).prop_map(Step::Kill),
        1 => Just(Step::Expire),
    ]
}

/// Simulates workers whose "rendering" of a bucket is a pure function of its inbox: it sends one
/// junk item to the right and one down, each carrying a hash of everything the bucket received.
/// The final per-bucket digests must not depend on the interleaving, on kills or on expiry.
fn run(nx: u32, ny: u32, steps: &[Step]) -> Vec<u64> {
    run_sharing(nx, ny, steps, None)
}

/// [`run`] with the frame's tail shared ([`Scheduler::set_sharing`]): every part of a shared
/// bucket must see the same work (the pixels of each band are a function of the whole inbox).
fn run_sharing(nx: u32, ny: u32, steps: &[Step], sharing: Option<(u32, u8)>) -> Vec<u64> {
    let mut s: Scheduler<u64> = Scheduler::new(nx, ny, 50);
    if let Some((below, parts)) = sharing {
        s.set_sharing(below, parts);
    }
    let mut part_digests: Vec<(BucketId, Part, u64)> = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            s.file(BucketId::new(i, j), u64::from(i * 131 + j * 7 + 1)).unwrap();
        }
    }
    let mut held: Vec<(WorkerId, Lease)> = Vec::new();
    let mut digest = vec![0u64; (nx * ny) as usize];
    let mut now = 0u64;
    // The junk part of rendering: everything a bucket forwards is a function of its inbox.
    let send_junk = |s: &mut Scheduler<u64>, l: Lease| -> u64 {
        let mut items: Vec<u64> = s.inbox(l.id).unwrap().to_vec();
        items.sort_unstable(); // the renderer's stable order: by key, never by arrival
        let h = items.iter().fold(0xcbf29ce484222325u64, |h, x| (h ^ x).wrapping_mul(0x100000001b3));
        let b = l.bucket;
        if !l.part.sends_junk() {
            assert!(s.stage(l.id, BucketId::new(nx - 1, ny - 1), 0).is_err(), "a pixel part sends no junk");
            return h;
        }
        if b.i + 1 < nx {
            s.stage(l.id, BucketId::new(b.i + 1, b.j), h ^ 1).unwrap();
        }
        if b.j + 1 < ny {
            s.stage(l.id, BucketId::new(b.i, b.j + 1), h ^ 2).unwrap();
        }
        h
    };
    // A whole bucket: junk (dropped by the scheduler when forwarded before), then RESULT.
    let render = |s: &mut Scheduler<u64>, l: Lease, digest: &mut Vec<u64>, parts: &mut Vec<(BucketId, Part, u64)>| {
        let h = send_junk(s, l);
        let c = s.complete(l.id).unwrap();
        let b = l.bucket;
        if l.part.sends_junk() {
            digest[(b.j * nx + b.i) as usize] = h;
        }
        parts.push((b, l.part, h));
        assert_eq!(c.bucket_done, s.state(b) == Ok(BucketState::Done));
    };
    for st in steps {
        now += 10;
        match st {
            Step::Ask(w) => {
                let w = WorkerId(u64::from(*w));
                s.heartbeat(w, now);
                if let Some(l) = s.lease(w, now) {
                    held.push((w, l));
                }
            }
            Step::AskEarly(w) => {
                let w = WorkerId(u64::from(*w));
                s.heartbeat(w, now);
                if let Some(l) = s.lease(w, now).or_else(|| s.lease_early(w, now)) {
                    held.push((w, l));
                }
            }
            Step::Complete(k) if !held.is_empty() => {
                let pick = *k as usize % held.len();
                if s.lease_info(held[pick].1.id).is_some() && !s.is_final(held[pick].1.id) {
                    // An early bucket waits for its neighbours (its holder keeps its samples).
                    assert_eq!(s.complete(held[pick].1.id), Err(SchedError::NotFinal(held[pick].1.bucket)));
                    continue;
                }
                let (_, l) = held.remove(pick);
                if s.lease_info(l.id).is_some() {
                    render(&mut s, l, &mut digest, &mut part_digests);
                } else {
                    // Fenced: a result for a revoked lease changes nothing.
                    assert!(s.complete(l.id).is_err());
                }
            }
            Step::Complete(_) => {}
            Step::Forward(k) if !held.is_empty() => {
                // Early forwarding: the junk goes out and is committed; sampling goes on, and
                // the RESULT (which sends the junk again) comes with a later Complete.
                let l = held[*k as usize % held.len()].1;
                if s.lease_info(l.id).is_some() && s.is_final(l.id) && !s.is_forwarded(l.id) {
                    send_junk(&mut s, l);
                    s.forward(l.id).unwrap();
                    assert!(s.is_forwarded(l.id));
                }
            }
            Step::Forward(_) => {}
            Step::Steal(k, w) if !held.is_empty() => {
                // A final, not yet forwarded bucket moves to another worker; its old lease is
                // fenced and its staged junk dropped.
                let pick = *k as usize % held.len();
                let old = held[pick].1;
                let thief = WorkerId(u64::from(*w));
                if s.lease_info(old.id).is_some() && s.is_final(old.id) && !s.is_forwarded(old.id) {
                    // Junk staged by the old holder (an early part's) must vanish with it.
                    if old.bucket.j + 1 < ny {
                        s.stage(old.id, BucketId::new(old.bucket.i, old.bucket.j + 1), u64::MAX).unwrap();
                    }
                    let new = s.steal(old.id, thief, now).unwrap();
                    assert_eq!(new.bucket, old.bucket);
                    assert!(s.lease_info(old.id).is_none(), "the old lease is fenced");
                    assert!(s.complete(old.id).is_err());
                    held[pick] = (thief, new);
                } else if s.lease_info(old.id).is_some() {
                    assert!(s.steal(old.id, thief, now).is_err(), "only final buckets not forwarded move");
                }
            }
            Step::Steal(..) => {}
            Step::Kill(w) => {
                s.revoke_worker(WorkerId(u64::from(*w)));
            }
            Step::Expire => {
                s.expire(now);
            }
        }
    }
    // Drain: one reliable worker finishes everything that is left.
    held.retain(|(_, l)| s.lease_info(l.id).is_some());
    loop {
        if let Some(k) = held.iter().position(|(_, l)| s.is_final(l.id)) {
            let (_, l) = held.remove(k);
            render(&mut s, l, &mut digest, &mut part_digests);
        } else if let Some(l) = s.lease(WorkerId(99), now) {
            render(&mut s, l, &mut digest, &mut part_digests);
        } else {
            break;
        }
    }
    assert!(held.is_empty(), "every early bucket becomes final once the others finish");
    assert!(s.is_finished(), "every bucket completes");
    assert_eq!(s.stats().done, nx * ny, "no bucket counted twice");
    let commits = u64::from((nx - 1) * ny + nx * (ny - 1));
    assert_eq!(s.stats().junk_committed, commits, "every junk item committed exactly once");
    for (b, part, h) in part_digests {
        assert_eq!(h, digest[(b.j * nx + b.i) as usize], "{b} part {part:?} rendered other work than its part 0");
    }
    digest
}

proptest! {
    #[test]
    fn any_interleaving_of_asks_results_forwards_steals_kills_and_expiry_gives_the_same_work(
        nx in 1u32..5, ny in 1u32..5, steps in proptest::collection::vec(step(), 0..120)
    ) {
        let reference = run(nx, ny, &[]);
        prop_assert_eq!(run(nx, ny, &steps), reference);
    }

    #[test]
    fn sharing_the_tail_in_parts_gives_the_same_work_under_any_interleaving(
        nx in 1u32..5, ny in 1u32..5, steps in proptest::collection::vec(step(), 0..120), below in 1u32..20, parts in 2u8..5
    ) {
        let reference = run(nx, ny, &[]);
        prop_assert_eq!(run_sharing(nx, ny, &steps, Some((below, parts))), reference);
    }
}

#[test]
fn parts_cover_every_row_of_a_bucket_once() {
    for of in 1u8..=8 {
        for height in [1u32, 7, 64, 255, 256] {
            let mut next = 0;
            for index in 0..of {
                let (a, b) = Part { index, of }.rows(height);
                assert_eq!(a, next, "{index}/{of} of {height}");
                assert!(b >= a && b - a <= height / u32::from(of) + 1);
                next = b;
            }
            assert_eq!(next, height);
        }
    }
}

#[test]
fn a_bucket_leased_in_the_tail_is_cut_into_parts_that_idle_workers_take() {
    // Four buckets in a row; sharing once fewer than three are unleased.
    let mut s: Scheduler<&str> = Scheduler::new(4, 1, 1000);
    s.set_sharing(3, 3);
    s.file(BucketId::new(2, 0), "mid").unwrap();
    s.file(BucketId::new(3, 0), "own").unwrap();
    let mut whole = Vec::new();
    for _ in 0..2 {
        let l = s.lease(W, 0).unwrap();
        assert_eq!(l.part, Part::WHOLE, "{}: four and three buckets unleased, not the tail", l.bucket);
        s.forward(l.id).unwrap();
        whole.push(l);
    }
    let third = s.lease(W, 0).unwrap();
    assert_eq!((third.bucket, third.part), (BucketId::new(2, 0), Part { index: 0, of: 3 }));
    s.stage(third.id, BucketId::new(3, 0), "junk").unwrap();
    // Its other parts go to the next workers that ask, before anything else is ready.
    let p1 = s.lease(WorkerId(2), 0).unwrap();
    let p2 = s.lease(WorkerId(3), 0).unwrap();
    assert_eq!((p1.bucket, p1.part), (BucketId::new(2, 0), Part { index: 1, of: 3 }));
    assert_eq!((p2.bucket, p2.part), (BucketId::new(2, 0), Part { index: 2, of: 3 }));
    assert!(s.lease(WorkerId(4), 0).is_none(), "B(3,0) waits for part 0's junk, not for the other parts");
    assert_eq!(s.stage(p1.id, BucketId::new(3, 0), "junk"), Err(SchedError::PixelsOnly(p1.id)));
    assert_eq!(s.forward(p1.id), Err(SchedError::PixelsOnly(p1.id)));
    assert!(s.is_forwarded(p1.id), "a pixel part is never stolen");
    assert_eq!(s.steal(p1.id, WorkerId(9), 0), Err(SchedError::NotStealable(p1.bucket)));
    // A lost part goes back to be leased again.
    s.revoke(p2.id).unwrap();
    let p2 = s.lease(WorkerId(5), 0).unwrap();
    assert_eq!(p2.part, Part { index: 2, of: 3 });
    let main_inbox = s.inbox(third.id).unwrap().to_vec();
    assert_eq!(s.inbox(p2.id).unwrap(), main_inbox.as_slice(), "every part renders the whole inbox");
    let c = s.forward(third.id).unwrap();
    assert_eq!(c.newly_ready, vec![BucketId::new(3, 0)]);
    let c = s.complete(third.id).unwrap();
    assert!(!c.bucket_done, "two parts are still out");
    assert_eq!(s.state(third.bucket), Ok(BucketState::Leased(third.id)));
    assert!(!s.complete(p1.id).unwrap().bucket_done);
    assert!(s.complete(p2.id).unwrap().bucket_done);
    assert_eq!(s.state(third.bucket), Ok(BucketState::Done));
    assert_eq!(s.stats().done, 1, "only completed buckets count; the first two await their RESULTs");
    let last = s.lease(W, 0).unwrap();
    assert_eq!(last.part, Part { index: 0, of: 3 }, "one bucket left, fewer than three");
    assert_eq!(s.inbox(last.id).unwrap(), &["own", "junk"]);
    assert_eq!(s.stats().shared_buckets, 2);
    assert_eq!(s.stats().part_leases, 3);
}

#[test]
fn a_shared_bucket_lost_before_its_result_keeps_its_parts_when_reissued() {
    let mut s: Scheduler<u8> = Scheduler::new(1, 1, 1000);
    s.set_sharing(2, 2);
    s.file(BucketId::new(0, 0), 7).unwrap();
    let a = s.lease(W, 0).unwrap();
    assert_eq!(a.part, Part { index: 0, of: 2 });
    let side = s.lease(WorkerId(2), 0).unwrap();
    assert!(!s.complete(side.id).unwrap().bucket_done);
    s.revoke(a.id).unwrap();
    let again = s.lease(WorkerId(3), 0).unwrap();
    assert_eq!(again.part, Part { index: 0, of: 2 }, "not cut again");
    assert!(s.lease(WorkerId(4), 0).is_none(), "its other part is in already");
    assert!(s.complete(again.id).unwrap().bucket_done);
    assert!(s.is_finished());
}

#[test]
fn a_bucket_far_heavier_than_those_before_it_is_cut_wherever_it_is_leased() {
    // A row of 12 buckets, far from the tail (sharing only below 2 unleased): ten light
    // buckets, then one of 100 times their weight, then a light one.
    let mut s: Scheduler<u64> = Scheduler::new(12, 1, 1000);
    s.set_sharing(2, 4);
    s.set_heavy_sharing(4, |w| *w);
    for i in 0..12 {
        s.file(BucketId::new(i, 0), if i == 10 { 1000 } else { 10 }).unwrap();
    }
    for i in 0..12u32 {
        let l = s.lease(W, 0).unwrap();
        assert_eq!(l.bucket, BucketId::new(i, 0));
        // B(10,0) for its weight, B(11,0) because it is the tail.
        let want = if i >= 10 { Part { index: 0, of: 4 } } else { Part::WHOLE };
        assert_eq!(l.part, want, "{}", l.bucket);
        if i == 10 {
            for index in 1..4 {
                assert_eq!(s.lease(WorkerId(2), 0).unwrap().part, Part { index, of: 4 });
            }
        }
        s.forward(l.id).unwrap();
    }
    assert_eq!((s.stats().shared_buckets, s.stats().heavy_shared), (2, 1), "B(10,0) for its weight, B(11,0) in the tail");
    // Off, the same bucket goes whole.
    let mut s: Scheduler<u64> = Scheduler::new(12, 1, 1000);
    s.set_sharing(2, 4);
    s.set_heavy_sharing(0, |w| *w);
    for i in 0..12 {
        s.file(BucketId::new(i, 0), if i == 10 { 1000 } else { 10 }).unwrap();
    }
    for _ in 0..11 {
        let l = s.lease(W, 0).unwrap();
        assert!(l.part.is_whole(), "{}", l.bucket);
        s.forward(l.id).unwrap();
    }
}

#[test]
fn a_bucket_heavier_than_the_work_left_per_slot_is_cut_before_the_tail() {
    // A row of 40 buckets, 4 slots (the tail: fewer than 4 left), every bucket of weight 10 but
    // B(20,0) and B(34,0), of 25 (2.5 means, under the factor of 4).
    let mut s: Scheduler<u64> = Scheduler::new(40, 1, 1000);
    s.set_sharing(4, 2);
    s.set_heavy_sharing(4, |w| *w);
    for i in 0..40 {
        s.file(BucketId::new(i, 0), if i == 20 || i == 34 { 25 } else { 10 }).unwrap();
    }
    let mut cut = Vec::new();
    for i in 0..40u32 {
        let l = s.lease(W, 0).unwrap();
        assert_eq!(l.bucket, BucketId::new(i, 0));
        if !l.part.is_whole() {
            cut.push(i);
            let other = s.lease(WorkerId(2), 0).unwrap();
            s.complete(other.id).unwrap();
        }
        s.forward(l.id).unwrap();
    }
    // B(20,0): 20 left, 5 per slot, 2.5 means is not more. B(34,0): 6 left, 1.5 per slot.
    // B(35,0) and B(36,0), one mean, are not more than 1.25 and 1. B(37,0) on: the tail.
    assert_eq!(cut, vec![34, 37, 38, 39]);
    assert_eq!((s.stats().shared_buckets, s.stats().heavy_shared), (4, 1));
}

#[test]
fn a_bucket_with_no_work_is_leased_whole_in_the_tail() {
    // Three buckets in a row, all in the tail; only the last is given work.
    let mut s: Scheduler<&str> = Scheduler::new(3, 1, 1000);
    s.set_sharing(4, 2);
    s.file(BucketId::new(2, 0), "own").unwrap();
    let empty = s.lease(W, 0).unwrap();
    assert_eq!(empty.part, Part::WHOLE, "nothing filed: only its background to render");
    s.stage(empty.id, BucketId::new(1, 0), "junk").unwrap();
    s.complete(empty.id).unwrap();
    let fed = s.lease(W, 0).unwrap();
    assert_eq!((fed.bucket, fed.part), (BucketId::new(1, 0), Part { index: 0, of: 2 }), "forwarded work is work");
    let side = s.lease(WorkerId(2), 0).unwrap();
    assert_eq!(side.part, Part { index: 1, of: 2 });
    s.complete(fed.id).unwrap();
    s.complete(side.id).unwrap();
    let own = s.lease(W, 0).unwrap();
    assert_eq!(own.part, Part { index: 0, of: 2 }, "filed work is work");
    assert_eq!(s.stats().shared_buckets, 2);
}

#[test]
fn early_lease_takes_a_waiting_bucket_only_when_nothing_is_ready() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 2, 1000);
    let early = s.lease_early(W, 0).unwrap();
    assert_eq!(early.bucket, BucketId::new(1, 0), "the waiting bucket of best priority, not the ready one");
    assert_eq!(s.state(BucketId::new(0, 0)), Ok(BucketState::Ready));
    assert!(!s.is_final(early.id));
    assert_eq!(s.complete(early.id), Err(SchedError::NotFinal(BucketId::new(1, 0))));
    assert!(s.lease_info(early.id).is_some(), "a refused result leaves the lease alive");
    assert_eq!(s.stats().early_leases, 1);
}

#[test]
fn junk_into_an_early_bucket_is_reported_and_it_becomes_final_with_its_neighbours() {
    let mut s: Scheduler<&str> = Scheduler::new(2, 1, 1000);
    s.file(BucketId::new(1, 0), "own").unwrap();
    let a = s.lease(W, 0).unwrap();
    let early = s.lease_early(WorkerId(2), 0).unwrap();
    assert_eq!(s.inbox(early.id).unwrap(), &["own"], "the early holder renders what is known");
    s.stage(a.id, BucketId::new(1, 0), "junk").unwrap();
    let c = s.complete(a.id).unwrap();
    assert_eq!(c.grown, vec![early.id]);
    assert_eq!(c.finalized, vec![early.id]);
    assert!(c.newly_ready.is_empty(), "it is leased already");
    assert_eq!(s.inbox(early.id).unwrap(), &["own", "junk"]);
    assert!(s.is_final(early.id));
    s.complete(early.id).unwrap();
    assert!(s.is_finished());
}

#[test]
fn a_revoked_early_lease_waits_again_and_keeps_its_work() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 1, 1000);
    s.file(BucketId::new(1, 0), 5).unwrap();
    let a = s.lease(W, 0).unwrap();
    let early = s.lease_early(WorkerId(2), 0).unwrap();
    s.revoke_worker(WorkerId(2));
    assert_eq!(s.state(early.bucket), Ok(BucketState::Waiting));
    s.complete(a.id).unwrap();
    let again = s.lease(W, 0).unwrap();
    assert_eq!(again.bucket, early.bucket);
    assert_eq!(s.inbox(again.id).unwrap(), &[5]);
}

#[test]
fn early_leases_go_by_diagonal_and_a_revoked_one_is_found_again() {
    let mut s: Scheduler<u8> = Scheduler::new(4, 3, 1000);
    // B(0,0) is ready, so early start takes every other bucket, diagonal by diagonal, j first.
    let leases: Vec<Lease> = std::iter::from_fn(|| s.lease_early(W, 0)).collect();
    let order: Vec<BucketId> = leases.iter().map(|l| l.bucket).collect();
    let expected: Vec<BucketId> = (1..6u32).flat_map(|d| (0..3u32).filter(move |&j| j <= d && d - j < 4).map(move |j| BucketId::new(d - j, j))).collect();
    assert_eq!(order, expected);
    // Losing the early lease of B(0,1) (diagonal 1) makes it the next early bucket again, even
    // though the search had moved past its diagonal.
    let b01 = leases.iter().find(|l| l.bucket == BucketId::new(0, 1)).unwrap();
    s.revoke(b01.id).unwrap();
    assert_eq!(s.lease_early(WorkerId(2), 0).map(|l| l.bucket), Some(BucketId::new(0, 1)));
    assert_eq!(s.lease_early(WorkerId(2), 0), None);
}

#[test]
fn forwarding_commits_junk_and_readies_neighbours_before_the_result() {
    let mut s: Scheduler<&str> = Scheduler::new(2, 2, 1000);
    let a = s.lease(W, 0).unwrap();
    s.stage(a.id, BucketId::new(1, 0), "right").unwrap();
    s.stage(a.id, BucketId::new(0, 1), "down").unwrap();
    let c = s.forward(a.id).unwrap();
    assert_eq!(c.committed, 2);
    assert_eq!(c.newly_ready, vec![BucketId::new(1, 0), BucketId::new(0, 1)]);
    assert_eq!(s.state(a.bucket), Ok(BucketState::Leased(a.id)), "still leased until its RESULT");
    assert!(s.is_forwarded(a.id));
    let right = s.lease(WorkerId(2), 0).unwrap();
    assert_eq!(s.inbox(right.id).unwrap(), &["right"]);
    assert!(s.is_final(right.id), "nothing more can arrive for it");
    // Junk sent after forwarding (or again) is dropped, not committed twice.
    s.stage(a.id, BucketId::new(1, 0), "right").unwrap();
    let done = s.complete(a.id).unwrap();
    assert_eq!((done.committed, done.newly_ready.len()), (0, 0));
    assert_eq!(s.inbox(right.id).unwrap(), &["right"]);
    assert_eq!(s.stats().junk_committed, 2);
    assert_eq!(s.stats().forwarded_early, 1);
    assert_eq!(s.state(a.bucket), Ok(BucketState::Done));
}

#[test]
fn forwarding_an_early_bucket_before_it_is_final_is_refused() {
    let mut s: Scheduler<u8> = Scheduler::new(2, 1, 1000);
    let _a = s.lease(W, 0).unwrap();
    let early = s.lease_early(WorkerId(2), 0).unwrap();
    assert_eq!(s.forward(early.id), Err(SchedError::NotFinal(early.bucket)));
    assert!(!s.is_forwarded(early.id));
}

#[test]
fn a_bucket_lost_after_forwarding_is_reissued_with_its_junk_delivered_once() {
    let mut s: Scheduler<&str> = Scheduler::new(2, 1, 1000);
    s.file(BucketId::new(0, 0), "own").unwrap();
    let a = s.lease(W, 0).unwrap();
    s.stage(a.id, BucketId::new(1, 0), "junk").unwrap();
    s.forward(a.id).unwrap();
    let right = s.lease(WorkerId(2), 0).unwrap();
    s.revoke_worker(W);
    assert_eq!(s.state(a.bucket), Ok(BucketState::Ready), "its neighbours are settled: ready at once");
    let again = s.lease(WorkerId(3), 0).unwrap();
    assert_eq!(again.bucket, a.bucket);
    assert_eq!(s.inbox(again.id).unwrap(), &["own"], "the same work, so the same pixels");
    assert!(s.is_forwarded(again.id));
    s.stage(again.id, BucketId::new(1, 0), "junk").unwrap();
    assert_eq!(s.forward(again.id).unwrap().committed, 0);
    s.complete(again.id).unwrap();
    s.complete(right.id).unwrap();
    assert!(s.is_finished());
    assert_eq!(s.stats().junk_committed, 1);
    assert_eq!(s.stats().done, 2);
}

#[test]
fn a_stolen_bucket_moves_with_its_whole_inbox_and_fences_its_old_lease() {
    let mut s: Scheduler<&str> = Scheduler::new(2, 2, 1000);
    s.file(BucketId::new(1, 0), "own").unwrap();
    let a = s.lease(W, 0).unwrap();
    let early = s.lease_early(WorkerId(2), 0).unwrap();
    assert_eq!(early.bucket, BucketId::new(1, 0));
    assert_eq!(s.steal(early.id, WorkerId(3), 0), Err(SchedError::NotStealable(early.bucket)), "not final yet");
    s.stage(early.id, BucketId::new(1, 1), "early junk").unwrap();
    s.stage(a.id, BucketId::new(1, 0), "junk").unwrap();
    s.forward(a.id).unwrap();
    let moved = s.steal(early.id, WorkerId(3), 5).unwrap();
    assert_eq!(moved.bucket, early.bucket);
    assert_eq!(s.lease_info(moved.id), Some((early.bucket, WorkerId(3))));
    assert_eq!(s.state(early.bucket), Ok(BucketState::Leased(moved.id)));
    assert_eq!(s.inbox(moved.id).unwrap(), &["own", "junk"], "everything the bucket has, for a render from scratch");
    assert_eq!(s.complete(early.id), Err(SchedError::StaleLease(early.id)), "the old holder is fenced");
    assert_eq!(s.stats().junk_discarded, 1, "the old holder's staged junk is dropped");
    assert_eq!((s.stats().leases_stolen, s.stats().leases_revoked), (1, 0));
    s.forward(moved.id).unwrap();
    assert_eq!(s.steal(moved.id, W, 6), Err(SchedError::NotStealable(early.bucket)), "its junk is out: it stays");
    s.complete(moved.id).unwrap();
    s.complete(a.id).unwrap();
    let below = s.lease(W, 7).unwrap();
    assert_eq!(below.bucket, BucketId::new(0, 1));
    s.complete(below.id).unwrap();
    let last = s.lease(W, 8).unwrap();
    assert_eq!(last.bucket, BucketId::new(1, 1));
    assert!(s.inbox(last.id).unwrap().is_empty(), "the old holder's junk never arrives");
}

#[test]
fn a_bucket_passed_over_stays_ready_for_another_worker() {
    let mut s: Scheduler<u32> = Scheduler::new(2, 2, 1000);
    let a = s.lease(W, 0).unwrap();
    s.complete(a.id).unwrap();
    // (1,0) and (0,1) are ready; a worker that failed (1,0) gets (0,1), then nothing.
    let avoid = |b: BucketId| b == BucketId::new(1, 0);
    assert_eq!(s.lease_avoiding(W, 0, avoid).map(|l| l.bucket), Some(BucketId::new(0, 1)));
    assert!(s.lease_avoiding(W, 0, avoid).is_none());
    assert_eq!(s.ready_count(), 1);
    assert_eq!(s.lease(WorkerId(2), 0).map(|l| l.bucket), Some(BucketId::new(1, 0)), "another worker takes it");
}

/// Renders a 3×3 frame where every bucket sends one junk item (its index) right and down,
/// journaling what settles, until `stop_after` buckets are done (plus one forwarded, not done);
/// returns the inbox each bucket was rendered from and the journal.
#[allow(clippy::type_complexity)]
fn run_journaled(s: &mut Scheduler<u32>, stop_after: usize) -> (BTreeMap<BucketId, Vec<u32>>, Vec<(BucketId, Vec<(BucketId, u32)>)>, Vec<BucketId>) {
    let (mut seen, mut settled, mut done) = (BTreeMap::new(), Vec::new(), Vec::new());
    let mut forwarded_one = false;
    while let Some(l) = s.lease(W, 0) {
        let mut inbox = s.inbox(l.id).unwrap().to_vec();
        inbox.sort_unstable();
        seen.insert(l.bucket, inbox);
        let me = l.bucket.j * 3 + l.bucket.i;
        for dest in [BucketId::new(l.bucket.i + 1, l.bucket.j), BucketId::new(l.bucket.i, l.bucket.j + 1)] {
            if dest.i < 3 && dest.j < 3 {
                s.stage(l.id, dest, me).unwrap();
            }
        }
        if !s.is_forwarded(l.id) {
            settled.push((l.bucket, s.staged(l.id).unwrap().to_vec()));
        }
        if done.len() == stop_after && !forwarded_one {
            s.forward(l.id).unwrap();
            forwarded_one = true;
            continue; // killed before its RESULT
        }
        if done.len() == stop_after {
            break;
        }
        s.complete(l.id).unwrap();
        done.push(l.bucket);
    }
    (seen, settled, done)
}

#[test]
fn a_resumed_frame_renders_its_unfinished_buckets_from_the_same_work() {
    let mut whole: Scheduler<u32> = Scheduler::new(3, 3, 1000);
    let (reference, _, _) = run_journaled(&mut whole, usize::MAX);
    assert!(whole.is_finished());
    for stop_after in 0..9 {
        let mut first: Scheduler<u32> = Scheduler::new(3, 3, 1000);
        let (_, settled, done) = run_journaled(&mut first, stop_after);
        let mut resumed: Scheduler<u32> = Scheduler::new(3, 3, 1000);
        assert_eq!(resumed.resume(settled, &done).unwrap() as usize, done.len());
        let (rest, _, _) = run_journaled(&mut resumed, usize::MAX);
        assert!(resumed.is_finished(), "stop after {stop_after}");
        assert_eq!(resumed.stats().restored as usize, done.len());
        assert_eq!(rest.len(), 9 - done.len(), "only the unfinished buckets are issued again");
        for (b, inbox) in rest {
            assert_eq!(inbox, reference[&b], "{b} after stopping at {stop_after}");
            assert!(!done.contains(&b));
        }
    }
}

#[test]
fn a_journal_that_skips_a_neighbour_is_refused_and_changes_nothing() {
    let mut s: Scheduler<u32> = Scheduler::new(2, 2, 1000);
    let bad = vec![(BucketId::new(1, 0), vec![])];
    assert_eq!(s.resume(bad, &[]), Err(SchedError::Unresumable(BucketId::new(1, 0))));
    let unsettled_done = s.resume(vec![], &[BucketId::new(0, 0)]);
    assert_eq!(unsettled_done, Err(SchedError::Unresumable(BucketId::new(0, 0))));
    assert_eq!(s.state(BucketId::new(0, 0)), Ok(BucketState::Ready));
    assert_eq!(s.stats().done, 0);
}

/// A frame where each "primitive" covers a rectangle of buckets `(i0, j0, i1, j1)`, filed in
/// its top-left bucket; rendering a bucket digests its inbox and passes, for each rectangle
/// holding it, an item right and down inside the rectangle (junk stays inside its primitive's
/// bound). Leases are completed in the order `picks` says. Returns each bucket's digest.
fn run_rectangles(nx: u32, ny: u32, rects: &[(u32, u32, u32, u32)], quiet: bool, picks: &[u8]) -> Vec<u64> {
    let mut s: Scheduler<u64> = Scheduler::new(nx, ny, u64::MAX);
    let inside = |r: &(u32, u32, u32, u32), i: u32, j: u32| i >= r.0 && i <= r.2 && j >= r.1 && j <= r.3;
    for (k, r) in rects.iter().enumerate() {
        s.file(BucketId::new(r.0, r.1), k as u64 + 1).unwrap();
    }
    if quiet {
        let map: Vec<bool> = (0..nx * ny).map(|k| !rects.iter().any(|r| inside(r, k % nx, k / nx))).collect();
        s.set_quiet(&map).unwrap();
    }
    let mut digest = vec![0u64; (nx * ny) as usize];
    let mut held: Vec<Lease> = Vec::new();
    for p in picks.iter().cycle() {
        if (p % 3 != 0 || held.is_empty())
            && let Some(l) = s.lease(W, 0)
        {
            held.push(l);
            continue;
        }
        if held.is_empty() {
            break;
        }
        let l = held.remove(*p as usize % held.len());
        let b = l.bucket;
        let mut items = s.inbox(l.id).unwrap().to_vec();
        items.sort_unstable();
        let h = items.iter().fold(0xcbf29ce484222325u64 ^ u64::from(b.i * 131 + b.j), |h, x| (h ^ x).wrapping_mul(0x100000001b3));
        for r in rects.iter().filter(|r| inside(r, b.i, b.j)) {
            if inside(r, b.i + 1, b.j) {
                s.stage(l.id, BucketId::new(b.i + 1, b.j), h ^ 1).unwrap();
            }
            if inside(r, b.i, b.j + 1) {
                s.stage(l.id, BucketId::new(b.i, b.j + 1), h ^ 2).unwrap();
            }
        }
        s.complete(l.id).unwrap();
        digest[(b.j * nx + b.i) as usize] = h;
    }
    assert!(s.is_finished(), "every bucket completes");
    assert_eq!(s.stats().junk_outside_reach, 0, "junk inside its rectangle is never dropped");
    digest
}

fn rectangle(nx: u32, ny: u32) -> impl Strategy<Value = (u32, u32, u32, u32)> {
    (0..nx, 0..ny, 0..nx, 0..ny).prop_map(|(a, b, c, d)| (a.min(c), b.min(d), a.max(c), b.max(d)))
}

proptest! {
    #[test]
    fn quiet_buckets_change_no_bucket_s_work_under_any_order(
        (nx, ny, rects) in (1u32..7, 1u32..7).prop_flat_map(|(nx, ny)| (Just(nx), Just(ny), proptest::collection::vec(rectangle(nx, ny), 0..5))),
        picks in proptest::collection::vec(any::<u8>(), 1..40)
    ) {
        let reference = run_rectangles(nx, ny, &rects, false, &[0]);
        prop_assert_eq!(run_rectangles(nx, ny, &rects, true, &picks), reference);
    }
}

#[test]
fn a_quiet_bucket_is_ready_at_once_and_holds_up_no_neighbour() {
    // 3×2; (1,0) is quiet: (2,0) waits only for... nothing to its left that can send it work.
    let mut s: Scheduler<u32> = Scheduler::new(3, 2, 1000);
    let mut quiet = vec![false; 6];
    quiet[1] = true;
    assert_eq!(s.set_quiet(&quiet), Ok(1));
    assert_eq!(s.state(BucketId::new(1, 0)), Ok(BucketState::Ready));
    assert_eq!(s.state(BucketId::new(2, 0)), Ok(BucketState::Ready), "its only left neighbour is quiet");
    assert_eq!(s.state(BucketId::new(1, 1)), Ok(BucketState::Waiting), "(0,1) may still send it work");
    assert_eq!(s.stats().quiet, 1);
    let first = s.lease(W, 0).unwrap();
    assert_eq!(first.bucket, BucketId::new(0, 0));
    assert_eq!(s.set_quiet(&quiet), Err(SchedError::BadQuietMap("the frame has started".into())));
}

#[test]
fn junk_across_a_quiet_bucket_is_dropped_and_counted() {
    let mut s: Scheduler<u32> = Scheduler::new(3, 1, 1000);
    s.set_quiet(&[false, true, false]).unwrap();
    let mut leases = Vec::new();
    while let Some(l) = s.lease(W, 0) {
        leases.push(l);
    }
    let first = leases.iter().find(|l| l.bucket == BucketId::new(0, 0)).unwrap();
    // (2,0) may already be rendered: junk reaching it across the quiet (1,0) must not count.
    s.stage(first.id, BucketId::new(2, 0), 7).unwrap();
    s.stage(first.id, BucketId::new(1, 0), 8).unwrap();
    assert_eq!(s.stats().junk_outside_reach, 2);
    s.complete(first.id).unwrap();
    assert_eq!(s.stats().junk_committed, 0);
}

#[test]
fn a_quiet_map_that_does_not_fit_is_refused() {
    let mut s: Scheduler<u32> = Scheduler::new(2, 2, 1000);
    assert!(matches!(s.set_quiet(&[true]), Err(SchedError::BadQuietMap(_))));
    s.file(BucketId::new(1, 1), 1).unwrap();
    assert_eq!(s.set_quiet(&[false, false, false, true]), Err(SchedError::BadQuietMap("B(1,1) holds filed work".into())));
    assert_eq!(s.stats().quiet, 0);
}

#[test]
fn a_resumed_frame_keeps_its_quiet_buckets() {
    // (1,0) quiet; (2,0) settled in an earlier run although (1,0) was not.
    let mut s: Scheduler<u32> = Scheduler::new(3, 1, 1000);
    s.set_quiet(&[false, true, false]).unwrap();
    assert_eq!(s.resume(vec![(BucketId::new(2, 0), Vec::new())], &[BucketId::new(2, 0)]), Ok(1));
    assert_eq!(s.state(BucketId::new(1, 0)), Ok(BucketState::Ready));
    assert_eq!(s.state(BucketId::new(0, 0)), Ok(BucketState::Ready));
}

/// A shared bucket with some parts in when its frame stopped: resumed, it keeps its cut and
/// only the missing parts are leased, part 0 from ready when it is missing (its junk not yet
/// committed), else none; the bucket is done with its last missing part.
#[test]
fn a_resumed_shared_bucket_leases_only_its_missing_parts() {
    // B(0,0) done and B(1,0) cut in four; B(1,0) sends "junk" to B(2,0).
    let settled_00 = (BucketId::new(0, 0), vec![(BucketId::new(1, 0), "from 00")]);
    let settled_10 = (BucketId::new(1, 0), vec![(BucketId::new(2, 0), "junk")]);
    let b = BucketId::new(1, 0);
    for (part0_in, settled) in [(true, vec![settled_00.clone(), settled_10.clone()]), (false, vec![settled_00.clone(), settled_10.clone()]), (false, vec![settled_00.clone()])] {
        let case = format!("part 0 in: {part0_in}, B(1,0) settled: {}", settled.len() == 2);
        let mut s: Scheduler<&str> = Scheduler::new(3, 1, 1000);
        let bands: Vec<(BucketId, Part)> = [0u8, 2].into_iter().filter(|&i| i > 0 || part0_in).map(|index| (b, Part { index, of: 4 })).collect();
        let was_settled = settled.len() == 2;
        assert_eq!(s.resume_shared(settled, &[BucketId::new(0, 0)], &bands), Ok(1), "{case}");
        assert_eq!(s.stats().restored_parts as usize, bands.len(), "{case}");
        let (mut leased, mut next) = (Vec::new(), None);
        let mut worker = 10;
        while let Some(l) = s.lease(WorkerId(worker), 0) {
            worker += 1;
            if l.bucket != b {
                assert!(was_settled, "{case}: B(2,0) is ready only once B(1,0)'s junk is committed");
                next = Some(l);
                continue;
            }
            assert_eq!(s.inbox(l.id).unwrap(), &["from 00"], "{case}: every part renders the restored inbox");
            leased.push(l);
        }
        let mut parts: Vec<u8> = leased.iter().map(|l| l.part.index).collect();
        parts.sort_unstable();
        let missing: Vec<u8> = (0..4).filter(|i| !bands.iter().any(|(_, p)| p.index == *i)).collect();
        assert_eq!(parts, missing, "{case}: only the missing parts are leased");
        assert!(leased.iter().all(|l| l.part.of == 4), "{case}: the bucket keeps its cut");
        let mut done = false;
        for l in &leased {
            if l.part.index == 0 {
                // Rendered again, part 0 sends its junk again: kept only if it was not committed.
                s.stage(l.id, BucketId::new(2, 0), "junk").unwrap();
                let c = s.forward(l.id).unwrap();
                assert_eq!(c.committed, usize::from(!was_settled), "{case}: junk committed once");
            }
            done = s.complete(l.id).unwrap().bucket_done;
        }
        assert!(done, "{case}: done with its last missing part");
        let last = next.or_else(|| s.lease(WorkerId(99), 0)).unwrap();
        assert_eq!(last.bucket, BucketId::new(2, 0), "{case}");
        assert_eq!(s.inbox(last.id).unwrap(), &["junk"], "{case}: B(1,0)'s junk is in B(2,0) once");
    }
}

#[test]
fn a_journal_of_parts_the_scheduler_cannot_reach_is_refused() {
    let b = BucketId::new(1, 0);
    let settled = || vec![(BucketId::new(0, 0), vec![])];
    let refused = |settled: Vec<(BucketId, Vec<(BucketId, u8)>)>, done: &[BucketId], parts: &[(BucketId, Part)]| {
        let mut s: Scheduler<u8> = Scheduler::new(2, 1, 1000);
        let r = s.resume_shared(settled, done, parts);
        assert_eq!(s.state(BucketId::new(0, 0)), Ok(BucketState::Ready), "nothing changed");
        r
    };
    let p = |index, of| (b, Part { index, of });
    assert_eq!(refused(vec![], &[], &[p(1, 2)]), Err(SchedError::Unresumable(b)), "not final");
    assert_eq!(refused(settled(), &[], &[p(0, 2)]), Err(SchedError::Unresumable(b)), "part 0 in, its bucket not settled");
    assert_eq!(refused(settled(), &[], &[p(1, 2), p(1, 2)]), Err(SchedError::Unresumable(b)), "a part twice");
    assert_eq!(refused(settled(), &[], &[p(1, 2), p(2, 3)]), Err(SchedError::Unresumable(b)), "two cuts");
    assert_eq!(refused(settled(), &[], &[p(2, 2)]), Err(SchedError::Unresumable(b)), "no such part");
    let all = [(BucketId::new(0, 0), vec![]), (b, vec![])];
    assert_eq!(refused(all.to_vec(), &[], &[p(0, 2), p(1, 2)]), Err(SchedError::Unresumable(b)), "every part in, not done");
    assert_eq!(refused(all.to_vec(), &[b], &[p(1, 2)]), Err(SchedError::Unresumable(b)), "done already");
}

#[test]
fn a_shared_bucket_beside_a_quiet_one_resumes_its_parts() {
    // B(0,0) quiet; B(1,0) was final at once, cut in two, and its part 1 came in.
    let mut s: Scheduler<u8> = Scheduler::new(2, 1, 1000);
    s.set_quiet(&[true, false]).unwrap();
    let b = BucketId::new(1, 0);
    assert_eq!(s.resume_shared(vec![], &[], &[(b, Part { index: 1, of: 2 })]), Ok(0));
    assert_eq!(s.stats().restored_parts, 1);
    let mut leased = Vec::new();
    while let Some(l) = s.lease(W, 0) {
        leased.push((l.bucket, l.part));
    }
    assert!(leased.contains(&(b, Part { index: 0, of: 2 })), "{leased:?}");
    assert!(!leased.contains(&(b, Part { index: 1, of: 2 })), "{leased:?}: part 1 is in");
}
