//! What the readiness rule allows: list scheduling of a frame's measured buckets on N ideal
//! workers, with and without the seed's "early start".
//!
//! Rendering is deterministic, so each bucket's cost is the same whatever order buckets run in,
//! and under the seed's rule a bucket waits for its left and upper neighbours. Greedy list
//! scheduling by the scheduler's own priority (i + j, then row, then column) on N workers with no
//! communication cost gives the makespan the rule permits: the ceiling on the farm's efficiency
//! `T1 / (N · TN)` before any network or master cost.
//!
//! *Early start* is the seed's second wish: a worker with nothing ready starts a waiting bucket,
//! renders what is already known, holds its samples, and finishes once the last junk is in. The
//! sampling hider is order-independent (nearest depth, ties and layers by key), so this would keep
//! the output byte-identical; only the part that must follow the last junk (sampling forwarded
//! grids and the pixel filter) stays on the chain of buckets.
//!
//! *Early forwarding* lets a bucket's neighbours go once its junk is out ([`BucketCost::forwarded`]),
//! while it samples and filters; `cost` there gives the plain rule.
//!
//! *Sharing the tail* ([`schedule_shared`]) cuts each bucket leased while fewer buckets than
//! workers are left into bands of rows ([`crate::Part`]): part 0 does the bucket's geometry
//! (split, dice, shade) and forwards its junk, every part samples and filters its band.

use crate::BucketId;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// One measured bucket.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BucketCost {
    /// The bucket.
    pub bucket: BucketId,
    /// What rendering it cost (any unit: nanoseconds, micropolygons...).
    pub cost: u64,
    /// The part of `cost` that must follow the arrival of its last junk (at least the pixel
    /// filter); the rest could run early, before the bucket is ready.
    pub late: u64,
    /// Early forwarding: how far into the bucket its junk was all out (its neighbours may start
    /// then); `cost` or more when it forwards at its end.
    pub forwarded: u64,
    /// The part of `cost` spent sampling and filtering: what divides among the parts of a
    /// shared bucket ([`schedule_shared`]).
    pub sampling: u64,
    /// No primitive reaches the bucket ([`crate::Scheduler::set_quiet`]).
    pub quiet: bool,
    /// It had no work when leased (nothing filed or forwarded): never cut into bands, as
    /// [`crate::Scheduler::set_sharing`] leaves such a bucket whole.
    pub empty: bool,
}

/// The rules [`schedule_shared`] follows besides sharing the tail.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SharedRules {
    /// Also cut a bucket leased whole while fewer are ready than workers idle (the frame's start).
    pub start: bool,
    /// Quiet buckets ([`BucketCost::quiet`]) are ready at once and hold up nobody.
    pub quiet: bool,
    /// What each lease costs before its work starts, in the unit of the costs (a farm's lease,
    /// PRIMS and the messages back): it delays the bucket's forwarding and its worker alike.
    pub latency: u64,
    /// Heavy buckets ([`crate::Scheduler::set_heavy_sharing`]) with this factor, weighed by
    /// their cost (a perfect weight: the farm weighs a bucket's inbox bytes): a bucket with work
    /// is also cut when it costs more than the mean of those with work leased before it (after
    /// 8) times the factor, or times the buckets left per slot (`below`), whichever is less.
    /// 0: off.
    pub heavy: u64,
}

/// What [`schedule_shared`] found: the frame's makespan and the work done (parts of shared
/// buckets repeat some geometry), both in the unit of [`BucketCost::cost`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SharedSchedule {
    /// When the last part ended.
    pub makespan: u64,
    /// Work done by all workers.
    pub work: u64,
}

/// List scheduling with early forwarding (no early start), sharing the tail as
/// [`crate::Scheduler::set_sharing`] does: a bucket leased from ready while fewer than `below`
/// buckets are left unleased is cut into `parts` bands. Part 0 costs the bucket's geometry
/// (`cost − sampling`) plus its band's share of `sampling`, and forwards where the whole bucket
/// would; every other part costs its share of the geometry (a part skips the primitives that
/// cannot reach its rows; taken as an even share) plus its band's sampling. Free workers take
/// spare parts first, then ready buckets, each by priority. With [`SharedRules::start`], a
/// bucket is also cut when, leased whole, it would leave workers idle with nothing ready (the
/// frame's start, where the diagonals are shorter than the farm is wide).
pub fn schedule_shared(nx: u32, ny: u32, buckets: &[BucketCost], workers: usize, below: usize, parts: u8, rules: SharedRules) -> SharedSchedule {
    let (nx, ny) = (nx.max(1) as usize, ny.max(1) as usize);
    let n = nx * ny;
    let mut cost = vec![(0u64, 0u64, 0u64); n];
    let mut quiet = vec![false; n];
    // Missing buckets cost nothing and hold nothing: empty.
    let mut empty = vec![true; n];
    for b in buckets {
        if (b.bucket.i as usize) < nx && (b.bucket.j as usize) < ny {
            let k = b.bucket.j as usize * nx + b.bucket.i as usize;
            cost[k] = (b.cost, b.forwarded.min(b.cost), b.sampling.min(b.cost));
            quiet[k] = rules.quiet && b.quiet;
            empty[k] = b.empty;
        }
    }
    let prio = |k: usize| Reverse(((k % nx + k / nx) as u64, (k / nx) as u64, (k % nx) as u64, k));
    // What each bucket waits for: its left and upper neighbours, unless they (or it) are quiet.
    let mut waits: Vec<u32> = (0..n).map(|k| if quiet[k] { 0 } else { u32::from(k % nx > 0 && !quiet[k - 1]) + u32::from(k >= nx && !quiet[k - nx]) }).collect();
    let mut ready: BinaryHeap<_> = (0..n).filter(|&k| waits[k] == 0).map(prio).collect();
    let (start, latency) = (rules.start, rules.latency);
    // Spare parts: (their bucket's priority, cost).
    type Priority = (u64, u64, u64, usize);
    let mut spare: BinaryHeap<Reverse<(Priority, u64)>> = BinaryHeap::new();
    // (time, bucket, forwarding?): a part's end frees a worker; forwarding frees neighbours.
    let mut events: BinaryHeap<Reverse<(u64, usize, bool)>> = BinaryHeap::new();
    let (mut now, mut idle, mut unleased, mut work) = (0u64, workers.max(1), n, 0u64);
    // Buckets with work leased so far and their cost, for the heavy rule's mean.
    let mut mean = crate::HeavyMean::default();
    let parts = u64::from(parts.max(1));
    loop {
        while idle > 0 {
            if let Some(Reverse((_, part_cost))) = spare.pop() {
                events.push(Reverse((now + latency + part_cost, usize::MAX, false)));
                work += part_cost;
            } else if let Some(Reverse(p)) = ready.pop() {
                let k = p.3;
                let (c, f, s) = cost[k];
                let heavy = rules.heavy > 0 && !empty[k] && mean.judge(c, rules.heavy, below as u64, unleased as u64);
                let cut = (unleased < below || heavy || (start && ready.len() + 1 < idle)) && parts > 1 && !empty[k];
                unleased -= 1;
                let first = if cut {
                    let geometry = c - s;
                    for _ in 1..parts {
                        spare.push(Reverse((p, geometry / parts + s / parts)));
                    }
                    geometry + s / parts
                } else {
                    c
                };
                events.push(Reverse((now + latency + f.min(first), k, true)));
                events.push(Reverse((now + latency + first, k, false)));
                work += first;
            } else {
                break;
            }
            idle -= 1;
        }
        let Some(Reverse((t, k, forwarding))) = events.pop() else { break };
        now = t;
        if !forwarding {
            idle += 1;
            continue;
        }
        let (i, j) = (k % nx, k / nx);
        if quiet[k] {
            continue; // nobody waits for it
        }
        for d in [(i + 1 < nx).then_some(k + 1), (j + 1 < ny).then_some(k + nx)].into_iter().flatten() {
            if quiet[d] {
                continue;
            }
            waits[d] -= 1;
            if waits[d] == 0 {
                ready.push(prio(d));
            }
        }
    }
    SharedSchedule { makespan: now, work }
}

/// The makespan of `buckets` (one entry per bucket of an `nx × ny` frame; missing buckets cost
/// nothing) on `workers` ideal workers under the seed's rule.
pub fn makespan(nx: u32, ny: u32, buckets: &[BucketCost], workers: usize) -> u64 {
    simulate(nx, ny, buckets, workers, None)
}

/// Like [`makespan`], but a worker with nothing ready may *start* a waiting bucket: it does the
/// bucket's early part (`cost − late`) at once and its late part once the bucket is ready, holding
/// its samples meanwhile. At most `parked` started buckets wait per worker (their sample buffers
/// are the memory this costs). Late parts go first, then whole ready buckets, then early starts,
/// each by priority.
pub fn makespan_early_start(nx: u32, ny: u32, buckets: &[BucketCost], workers: usize, parked: usize) -> u64 {
    simulate(nx, ny, buckets, workers, Some(parked))
}

/// Where a bucket is in the simulation.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Phase {
    Untouched,
    EarlyRunning,
    Parked,
    Finishing,
    Done,
}

fn simulate(nx: u32, ny: u32, buckets: &[BucketCost], workers: usize, early: Option<usize>) -> u64 {
    let (nx, ny) = (nx.max(1) as usize, ny.max(1) as usize);
    let n = nx * ny;
    let mut cost = vec![0u64; n];
    let mut late = vec![0u64; n];
    let mut forwarded = vec![0u64; n];
    for b in buckets {
        if (b.bucket.i as usize) < nx && (b.bucket.j as usize) < ny {
            let k = b.bucket.j as usize * nx + b.bucket.i as usize;
            cost[k] = b.cost;
            late[k] = b.late.min(b.cost);
            forwarded[k] = b.forwarded.min(b.cost);
        }
    }
    // When a part starting at `t` puts the bucket's junk out: a whole bucket at its forwarding
    // point, a late part as far into it as that point lies past the early part.
    let forward_at = |k: usize, t: u64, whole: bool| if whole { t + forwarded[k] } else { t + forwarded[k].saturating_sub(cost[k] - late[k]).min(late[k]) };
    let dependants = |k: usize| {
        let (i, j) = (k % nx, k / nx);
        [(i + 1 < nx).then_some(k + 1), (j + 1 < ny).then_some(k + nx)].into_iter().flatten()
    };
    let mut waits: Vec<u32> = (0..n).map(|k| u32::from(k % nx > 0) + u32::from(k >= nx)).collect();
    let prio = |k: usize| Reverse(((k % nx + k / nx) as u64, (k / nx) as u64, (k % nx) as u64, k));
    let workers = workers.max(1);
    let mut phase = vec![Phase::Untouched; n];
    let mut ready: BinaryHeap<_> = (0..n).filter(|&k| waits[k] == 0).map(prio).collect();
    let mut late_ready: BinaryHeap<_> = BinaryHeap::new();
    let mut untouched: BinaryHeap<_> = (0..n).map(prio).collect();
    let mut started = 0usize; // early parts running or parked
    // Events by time: (time, bucket, what). A part's end frees its worker; forwarding frees
    // the bucket's neighbours.
    const FORWARD: u8 = 0;
    const EARLY_END: u8 = 1;
    const END: u8 = 2;
    let mut running: BinaryHeap<Reverse<(u64, usize, u8)>> = BinaryHeap::new();
    let (mut now, mut idle, mut finished) = (0u64, workers, 0usize);
    while finished < n {
        while idle > 0 {
            if let Some(Reverse((_, _, _, k))) = late_ready.pop() {
                running.push(Reverse((forward_at(k, now, false), k, FORWARD)));
                running.push(Reverse((now + late[k], k, END)));
            } else if let Some(Reverse((_, _, _, k))) = ready.pop() {
                if phase[k] != Phase::Untouched {
                    continue; // started early: its late part is queued when it parks
                }
                phase[k] = Phase::Finishing;
                running.push(Reverse((forward_at(k, now, true), k, FORWARD)));
                running.push(Reverse((now + cost[k], k, END)));
            } else if early.is_some_and(|cap| started < cap * workers) {
                let Some(Reverse((_, _, _, k))) = untouched.pop() else { break };
                if phase[k] != Phase::Untouched {
                    continue;
                }
                phase[k] = Phase::EarlyRunning;
                started += 1;
                running.push(Reverse((now + cost[k] - late[k], k, EARLY_END)));
            } else {
                break;
            }
            idle -= 1;
        }
        let Some(Reverse((t, k, what))) = running.pop() else { break };
        now = t;
        if what == END {
            idle += 1;
            phase[k] = Phase::Done;
            finished += 1;
            continue;
        }
        if what == EARLY_END {
            idle += 1;
            phase[k] = Phase::Parked;
            if waits[k] == 0 {
                phase[k] = Phase::Finishing;
                started -= 1;
                late_ready.push(prio(k));
            }
            continue;
        }
        for d in dependants(k) {
            waits[d] -= 1;
            if waits[d] == 0 {
                match phase[d] {
                    Phase::Parked => {
                        phase[d] = Phase::Finishing;
                        started -= 1;
                        late_ready.push(prio(d));
                    }
                    Phase::Untouched => ready.push(prio(d)),
                    // An early part still running is queued when it ends.
                    _ => {}
                }
            }
        }
    }
    now
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Buckets of cost 10 whose last 1 must follow their junk.
    fn uniform(nx: u32, ny: u32) -> Vec<BucketCost> {
        (0..ny)
            .flat_map(|j| (0..nx).map(move |i| BucketId::new(i, j)))
            .map(|b| BucketCost { bucket: b, cost: 10, late: 1, forwarded: 10, sampling: 8, quiet: false, empty: false })
            .collect()
    }

    #[test]
    fn the_seed_rule_is_bounded_by_the_diagonal_chain() {
        // 13 × 10 buckets: 22 anti-diagonals, so no number of workers beats 22 buckets in a row.
        let b = uniform(13, 10);
        assert_eq!(makespan(13, 10, &b, 1), 1300);
        let eight = makespan(13, 10, &b, 8);
        assert!((220..=260).contains(&eight), "{eight}");
        assert_eq!(makespan(13, 10, &b, 1000), 220);
    }

    #[test]
    fn early_start_leaves_only_the_late_parts_on_the_chain() {
        // With enough workers: the first bucket whole, then 21 late parts down the chain.
        let b = uniform(13, 10);
        assert_eq!(makespan_early_start(13, 10, &b, 1000, 1), 10 + 21);
        assert_eq!(makespan_early_start(13, 10, &b, 1, 1), 1300, "one worker does the same work in any order");
        let eight = makespan_early_start(13, 10, &b, 8, 2);
        assert!(eight < makespan(13, 10, &b, 8), "{eight}");
        assert!(eight >= 1300 / 8, "{eight}: never better than perfect sharing");
    }

    #[test]
    fn early_start_with_no_parking_room_is_the_plain_schedule() {
        let b = uniform(6, 5);
        assert_eq!(makespan_early_start(6, 5, &b, 4, 0), makespan(6, 5, &b, 4));
    }

    #[test]
    fn missing_buckets_cost_nothing_but_still_gate_their_neighbours() {
        let b = vec![BucketCost { bucket: BucketId::new(1, 1), cost: 5, late: 5, forwarded: 5, sampling: 4, quiet: false, empty: false }];
        assert_eq!(makespan(2, 2, &b, 4), 5);
    }

    #[test]
    fn early_forwarding_takes_sampling_off_the_chain() {
        // Junk out after 3 of 10: with enough workers the chain is 21 forwarding points plus
        // the last bucket whole.
        let mut b = uniform(13, 10);
        for c in &mut b {
            c.forwarded = 3;
        }
        assert_eq!(makespan(13, 10, &b, 1000), 21 * 3 + 10);
        assert_eq!(makespan(13, 10, &b, 1), 1300, "the same work");
        let eight = makespan(13, 10, &b, 8);
        assert!(eight < makespan(13, 10, &uniform(13, 10), 8), "{eight}");
        assert!(eight >= 1300 / 8, "{eight}");
    }

    #[test]
    fn sharing_the_tail_spreads_the_last_buckets_over_idle_workers() {
        // Junk out early, so the chain is short and the tail is the last buckets' own cost.
        let mut b = uniform(4, 2);
        for c in &mut b {
            (c.cost, c.forwarded, c.sampling) = (100, 5, 80);
        }
        let plain = schedule_shared(4, 2, &b, 16, 0, 1, SharedRules::default());
        assert_eq!(plain, SharedSchedule { makespan: makespan(4, 2, &b, 16), work: 800 }, "no sharing: the plain schedule");
        let shared = schedule_shared(4, 2, &b, 16, 16, 4, SharedRules::default());
        assert!(shared.makespan < plain.makespan, "{shared:?} against {plain:?}");
        // Each cut bucket does its geometry (20) once in part 0 and a quarter of it in each other part.
        assert_eq!(shared.work, 8 * (20 + 80 + 3 * 5));
        assert_eq!(schedule_shared(4, 2, &b, 1, 16, 4, SharedRules::default()).makespan, shared.work, "one worker does every part in turn");
        // Buckets with no work are left whole, as the scheduler leaves them.
        for c in b.iter_mut().filter(|c| c.bucket.i % 2 == 0) {
            c.empty = true;
        }
        assert_eq!(schedule_shared(4, 2, &b, 16, 16, 4, SharedRules::default()).work, 4 * 100 + 4 * (20 + 80 + 3 * 5), "four cut, four whole");
    }

    #[test]
    fn a_bucket_heavier_than_the_work_left_per_slot_is_cut_and_the_frame_ends_sooner() {
        // A row of 20 buckets of cost 10 (junk out at 1), 4 workers, the tail below 4 left;
        // B(14,0) costs 100, most of it sampling: leased whole it ends the frame alone.
        let mut b = uniform(20, 1);
        for c in &mut b {
            (c.cost, c.forwarded, c.sampling) = if c.bucket.i == 14 { (100, 1, 88) } else { (10, 1, 8) };
        }
        let tail = schedule_shared(20, 1, &b, 4, 4, 4, SharedRules::default());
        let heavy = schedule_shared(20, 1, &b, 4, 4, 4, SharedRules { heavy: 4, ..SharedRules::default() });
        assert!(heavy.makespan < tail.makespan, "{heavy:?} against {tail:?}");
        // B(14,0) cut too: its geometry (12) once in part 0 and a quarter of it in three more.
        assert_eq!(heavy.work - tail.work, 3 * (12 / 4), "{heavy:?} against {tail:?}");
    }

    #[test]
    fn quiet_buckets_take_their_chain_off_the_frame_s_start() {
        // A 6 × 4 frame whose top two rows are empty and quiet: with latency per lease, the
        // plain rule walks the quiet rows' diagonals before the work below can start.
        let mut b = uniform(6, 4);
        for c in &mut b {
            (c.cost, c.forwarded, c.sampling) = if c.bucket.j < 2 { (1, 1, 1) } else { (100, 10, 80) };
            c.quiet = c.bucket.j < 2;
        }
        let rules = SharedRules { latency: 20, ..SharedRules::default() };
        let plain = schedule_shared(6, 4, &b, 24, 0, 1, rules);
        let quiet = schedule_shared(6, 4, &b, 24, 0, 1, SharedRules { quiet: true, ..rules });
        assert_eq!(quiet.work, plain.work, "the same work");
        // The plain chain reaches the first working bucket after two quiet steps of 21 each.
        assert_eq!(plain.makespan - quiet.makespan, 2 * 21, "{plain:?} against {quiet:?}");
        assert_eq!(schedule_shared(6, 4, &b, 1, 0, 1, SharedRules { quiet: true, ..rules }).makespan, plain.work + 24 * 20, "one worker does it all");
    }
}
