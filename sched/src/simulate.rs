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
}

/// The makespan of `buckets` (one entry per bucket of an `nx × ny` frame; missing buckets cost 0
/// and reach only themselves) on `workers` ideal workers under `rule`.
pub fn makespan(nx: u32, ny: u32, buckets: &[BucketCost], rule: Readiness, workers: usize) -> u64 {
    let (nx, ny) = (nx.max(1) as usize, ny.max(1) as usize);
    let n = nx * ny;
    let idx = |b: BucketId| b.j as usize * nx + b.i as usize;
    let mut cost = vec![0u64; n];
    let mut reach: Vec<BucketId> = (0..n).map(|k| BucketId::new((k % nx) as u32, (k / nx) as u32)).collect();
    for b in buckets {
        if (b.bucket.i as usize) < nx && (b.bucket.j as usize) < ny {
            let k = idx(b.bucket);
            cost[k] = b.cost;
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
    let mut ready: BinaryHeap<_> = (0..n).filter(|&k| waits[k] == 0).map(prio).collect();
    // Running buckets by finish time; idle workers take the best ready bucket at each event.
    let mut running: BinaryHeap<Reverse<(u64, usize)>> = BinaryHeap::new();
    let (mut now, mut idle, mut finished) = (0u64, workers.max(1), 0usize);
    while finished < n {
        while idle > 0 {
            let Some(Reverse((_, _, _, k))) = ready.pop() else { break };
            running.push(Reverse((now + cost[k], k)));
            idle -= 1;
        }
        let Some(Reverse((t, k))) = running.pop() else { break };
        now = t;
        idle += 1;
        finished += 1;
        for &d in &dependants[k] {
            waits[d] -= 1;
            if waits[d] == 0 {
                ready.push(prio(d));
            }
        }
    }
    now
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(nx: u32, ny: u32, reach_of: impl Fn(BucketId) -> BucketId) -> Vec<BucketCost> {
        (0..ny).flat_map(|j| (0..nx).map(move |i| BucketId::new(i, j))).map(|b| BucketCost { bucket: b, reach: reach_of(b), cost: 1 }).collect()
    }

    #[test]
    fn the_seed_rule_is_bounded_by_the_diagonal_chain() {
        // 13 × 10 unit buckets: 22 anti-diagonals, so 8 workers cannot beat 22 steps.
        let b = uniform(13, 10, |b| b);
        assert_eq!(makespan(13, 10, &b, Readiness::Seed, 1), 130);
        let eight = makespan(13, 10, &b, Readiness::Seed, 8);
        assert!((22..=26).contains(&eight), "{eight}");
        assert_eq!(makespan(13, 10, &b, Readiness::Seed, 1000), 22);
    }

    #[test]
    fn the_reach_rule_runs_independent_buckets_side_by_side() {
        let b = uniform(13, 10, |b| b);
        assert_eq!(makespan(13, 10, &b, Readiness::Reach, 8), 17, "ceil(130 / 8)");
        assert_eq!(makespan(13, 10, &b, Readiness::Reach, 1000), 1);
    }

    #[test]
    fn a_bucket_reaching_the_whole_frame_serialises_like_the_seed_rule() {
        let b = uniform(4, 4, |_| BucketId::new(3, 3));
        // Every bucket waits for all buckets above-left of it: the seed's rule, chain of 7.
        assert_eq!(makespan(4, 4, &b, Readiness::Reach, 16), 7);
        assert_eq!(makespan(4, 4, &b, Readiness::Seed, 16), 7);
        assert_eq!(makespan(4, 4, &b, Readiness::Reach, 2), makespan(4, 4, &b, Readiness::Seed, 2));
    }
}
