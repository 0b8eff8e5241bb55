//! What a readiness rule allows: list scheduling of a frame's measured buckets on N ideal workers.
//!
//! Given each bucket's cost and its final reach (both independent of the order buckets run in,
//! because rendering is deterministic), the buckets a bucket waits for are fixed: under
//! [`Readiness::Seed`] its left and upper neighbours, under [`Readiness::Reach`] every other bucket
//! whose reach covers it. Greedy list scheduling by the scheduler's own priority (i + j, then row,
//! then column) on `workers` workers with no communication cost gives the makespan the rule
//! permits: the ceiling on the farm's efficiency `T1 / (N · TN)` before any network or master cost.

use crate::{BucketId, Readiness};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// One measured bucket.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BucketCost {
    /// The bucket.
    pub bucket: BucketId,
    /// Its reach when it was leased (final: nothing more arrives for a leased bucket).
    pub reach: BucketId,
    /// What rendering it cost (any unit: nanoseconds, micropolygons...).
    pub cost: u64,
    /// The part of `cost` that must follow the arrival of its last junk (at least the pixel
    /// filter); the rest could run early, before the bucket is ready (the seed's second wish).
    pub late: u64,
}

/// The makespan of `buckets` (one entry per bucket of an `nx × ny` frame; missing buckets cost 0
/// and reach only themselves) on `workers` ideal workers under `rule`.
pub fn makespan(nx: u32, ny: u32, buckets: &[BucketCost], rule: Readiness, workers: usize) -> u64 {
    simulate(nx, ny, buckets, rule, workers, None)
}

/// Like [`makespan`], but a worker with nothing ready may *start* a waiting bucket: it does the
/// bucket's early part (`cost − late`) at once and its late part once the bucket is ready, holding
/// its samples meanwhile. At most `parked` started buckets wait per worker (their sample buffers
/// are the memory this costs). Late parts go first, then buckets by priority.
pub fn makespan_early_start(nx: u32, ny: u32, buckets: &[BucketCost], rule: Readiness, workers: usize, parked: usize) -> u64 {
    simulate(nx, ny, buckets, rule, workers, Some(parked))
}

fn simulate(nx: u32, ny: u32, buckets: &[BucketCost], rule: Readiness, workers: usize, early: Option<usize>) -> u64 {
    let (nx, ny) = (nx.max(1) as usize, ny.max(1) as usize);
    let n = nx * ny;
    let idx = |b: BucketId| b.j as usize * nx + b.i as usize;
    let mut cost = vec![0u64; n];
    let mut late = vec![0u64; n];
    let mut reach: Vec<BucketId> = (0..n).map(|k| BucketId::new((k % nx) as u32, (k / nx) as u32)).collect();
    for b in buckets {
        if (b.bucket.i as usize) < nx && (b.bucket.j as usize) < ny {
            let k = idx(b.bucket);
            cost[k] = b.cost;
            late[k] = b.late.min(b.cost);
            reach[k] = BucketId::new(b.reach.i.min(nx as u32 - 1).max(b.bucket.i), b.reach.j.min(ny as u32 - 1).max(b.bucket.j));
        }
    }
    // Dependants of each bucket and how many buckets each one waits for.
    let mut dependants: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut waits = vec![0u32; n];
    for k in 0..n {
        let (i, j) = (k % nx, k / nx);
        match rule {
            Readiness::Seed => {
                for (di, dj) in [(1, 0), (0, 1)] {
                    if i + di < nx && j + dj < ny {
                        let d = (j + dj) * nx + i + di;
                        dependants[k].push(d);
                        waits[d] += 1;
                    }
                }
            }
            Readiness::Reach => {
                let r = reach[k];
                for jj in j..=r.j as usize {
                    for ii in i..=r.i as usize {
                        let d = jj * nx + ii;
                        if d != k {
                            dependants[k].push(d);
                            waits[d] += 1;
                        }
                    }
                }
            }
        }
    }
    let prio = |k: usize| Reverse(((k % nx + k / nx) as u64, (k / nx) as u64, (k % nx) as u64, k));
    let workers = workers.max(1);
    // Phase of each bucket: 0 untouched, 1 early part running, 2 parked (early part done, not
    // ready), 3 late part or whole bucket queued/running, 4 done.
    let mut phase = vec![0u8; n];
    let mut ready: BinaryHeap<_> = (0..n).filter(|&k| waits[k] == 0).map(prio).collect();
    // Parked buckets that became ready: their late parts, by priority.
    let mut late_ready: BinaryHeap<_> = BinaryHeap::new();
    let mut untouched: BinaryHeap<_> = (0..n).map(prio).collect();
    let mut started = 0usize; // early parts running or parked
    // Running tasks by finish time: (time, bucket, is an early part).
    let mut running: BinaryHeap<Reverse<(u64, usize, bool)>> = BinaryHeap::new();
    let (mut now, mut idle, mut finished) = (0u64, workers, 0usize);
    while finished < n {
        while idle > 0 {
            if let Some(Reverse((_, _, _, k))) = late_ready.pop() {
                running.push(Reverse((now + late[k], k, false)));
            } else if let Some(Reverse((_, _, _, k))) = ready.pop() {
                if phase[k] != 0 {
                    continue; // started early: its late part is queued when it parks
                }
                phase[k] = 3;
                running.push(Reverse((now + cost[k], k, false)));
            } else if let Some(cap) = early.filter(|&cap| started < cap * workers) {
                let _ = cap;
                let Some(Reverse((_, _, _, k))) = untouched.pop() else { break };
                if phase[k] != 0 {
                    continue;
                }
                phase[k] = 1;
                started += 1;
                running.push(Reverse((now + cost[k] - late[k], k, true)));
            } else {
                break;
            }
            idle -= 1;
        }
        let Some(Reverse((t, k, early_part))) = running.pop() else { break };
        now = t;
        idle += 1;
        if early_part {
            phase[k] = 2;
            if waits[k] == 0 {
                phase[k] = 3;
                started -= 1;
                late_ready.push(prio(k));
            }
            continue;
        }
        phase[k] = 4;
        finished += 1;
        for &d in &dependants[k] {
            waits[d] -= 1;
            if waits[d] == 0 {
                if phase[d] == 2 {
                    phase[d] = 3;
                    started -= 1;
                    late_ready.push(prio(d));
                } else if phase[d] == 0 {
                    ready.push(prio(d));
                }
                // phase 1: it is queued when its early part ends.
            }
        }
    }
    now
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(nx: u32, ny: u32, reach_of: impl Fn(BucketId) -> BucketId) -> Vec<BucketCost> {
        (0..ny).flat_map(|j| (0..nx).map(move |i| BucketId::new(i, j))).map(|b| BucketCost { bucket: b, reach: reach_of(b), cost: 10, late: 1 }).collect()
    }

    #[test]
    fn the_seed_rule_is_bounded_by_the_diagonal_chain() {
        // 13 × 10 unit buckets: 22 anti-diagonals, so 8 workers cannot beat 22 steps.
        let b = uniform(13, 10, |b| b);
        assert_eq!(makespan(13, 10, &b, Readiness::Seed, 1), 1300);
        let eight = makespan(13, 10, &b, Readiness::Seed, 8);
        assert!((220..=260).contains(&eight), "{eight}");
        assert_eq!(makespan(13, 10, &b, Readiness::Seed, 1000), 220);
    }

    #[test]
    fn the_reach_rule_runs_independent_buckets_side_by_side() {
        let b = uniform(13, 10, |b| b);
        assert_eq!(makespan(13, 10, &b, Readiness::Reach, 8), 170, "ceil(130 / 8) buckets each");
        assert_eq!(makespan(13, 10, &b, Readiness::Reach, 1000), 10);
    }

    #[test]
    fn a_bucket_reaching_the_whole_frame_serialises_like_the_seed_rule() {
        let b = uniform(4, 4, |_| BucketId::new(3, 3));
        // Every bucket waits for all buckets above-left of it: the seed's rule, chain of 7.
        assert_eq!(makespan(4, 4, &b, Readiness::Reach, 16), 70);
        assert_eq!(makespan(4, 4, &b, Readiness::Seed, 16), 70);
        assert_eq!(makespan(4, 4, &b, Readiness::Reach, 2), makespan(4, 4, &b, Readiness::Seed, 2));
    }

    #[test]
    fn early_start_leaves_only_the_late_parts_on_the_chain() {
        // Unit buckets of cost 10 with a late part of 1: with enough workers the chain of 22
        // diagonals costs 22 late parts after one early part, not 22 whole buckets.
        let b = uniform(13, 10, |b| b);
        assert_eq!(makespan_early_start(13, 10, &b, Readiness::Seed, 1000, 1), 9 + 22);
        let one = makespan_early_start(13, 10, &b, Readiness::Seed, 1, 1);
        assert_eq!(one, 1300, "one worker does the same work in any order");
        let eight = makespan_early_start(13, 10, &b, Readiness::Seed, 8, 2);
        assert!(eight < makespan(13, 10, &b, Readiness::Seed, 8), "{eight}");
        assert!(eight >= 1300 / 8, "{eight}: never better than perfect sharing");
    }

    #[test]
    fn early_start_with_no_parking_room_is_the_plain_schedule() {
        let b = uniform(6, 5, |b| b);
        assert_eq!(makespan_early_start(6, 5, &b, Readiness::Seed, 4, 0), makespan(6, 5, &b, Readiness::Seed, 4));
    }
}
