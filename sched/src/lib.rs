//! The seed's bucket scheduler as a pure state machine, shared by `reyes render`'s threads and the
//! farm master's gRPC streams: one scheduler implementation, two transports.
//!
//! A frame is cut into `nx × ny` buckets. Bucket B(i, j) (column i, row j) becomes **ready** once
//! B(i−1, j) and B(i, j−1) are done: work only ever flows right and down (see
//! `shared/design-notes.md`), so after that nothing more can arrive for it. Ready buckets are handed
//! out by priority i + j (then row, then column: a stable, deterministic tie-break).
//!
//! Every handed-out bucket carries a **lease**. Work items ("junk": split primitives and shaded
//! micropolygons) sent from a bucket to later buckets are *staged* under the sender's lease and
//! committed into the destinations' inboxes only when that lease completes. A lease that is revoked
//! (worker lost, heartbeat timeout) drops its staged junk and its bucket is issued again under a new
//! lease; anything arriving later under the old lease is refused (fencing). Nothing is applied twice.
//!
//! **Quiet buckets**: a bucket no primitive's reach touches ([`Scheduler::set_quiet`]: the
//! filer knows every primitive's screen bound, and a primitive's pieces and grids stay inside
//! it) can receive nothing, so it is ready from the start and holds up none of its neighbours.
//! A bucket's junk can only come from primitives whose bound covers it, and such a bound covers
//! the whole rectangle from the primitive's home bucket to it, none of it quiet: the bucket still
//! waits, through its non-quiet left and upper neighbours, for every bucket that can send it
//! anything. So the empty buckets above and left of an object no longer form a chain the object
//! waits for. Junk staged across a quiet bucket (geometry straying out of its own bound, which
//! the rule assumes cannot happen) is dropped whatever the timing, so the image stays the same
//! whatever the order.
//!
//! **Early start** (the seed's second wish): when nothing is ready, a waiting bucket may be leased
//! early ([`Scheduler::lease_early`]). Its holder renders the work known so far and keeps its
//! samples; junk committed into it later is reported ([`Completion::grown`]), and once its
//! neighbours are done it is final ([`Completion::finalized`]) and may complete. The hider is
//! order-independent, so the image is the same as when the bucket waits.
//!
//! **Early forwarding**: a final bucket's junk is complete as soon as its holder has split,
//! diced and shaded everything it was given — before sampling and filtering, the bulk of the
//! work. [`Scheduler::forward`] commits it then, and the bucket counts as settled for its
//! neighbours' readiness while its holder goes on to sample and filter; [`Scheduler::complete`]
//! (RESULT) only marks it done. Should the lease be lost after that, the bucket is re-issued
//! with its junk already delivered: what the new holder sends again is dropped, so nothing is
//! applied twice. The rendering is a pure function of a bucket's work, so the junk is the same.
//!
//! **Work stealing**: a final bucket queued behind a busy holder's other work holds up every
//! bucket after it, while other workers may be idle. [`Scheduler::steal`] moves it, under a new
//! lease, to a worker that can start it now; the old lease is fenced like a revoked one.
//!
//! **Sharing a bucket** (the frame's tail): with few buckets left and many workers, the last
//! heavy buckets would leave most workers idle. [`Scheduler::set_sharing`] lets a ready bucket
//! leased in the tail be cut into [`Part`]s, bands of its pixel rows, each its own lease: part 0
//! renders everything (it sends the bucket's junk, forwards it and settles the bucket for its
//! neighbours) but samples only its rows; the other parts render the same work for their rows
//! only and send no junk. The bucket is done once every part's result is in. Sampling and the
//! pixel filter are most of a bucket's time and divide among the parts; each pixel is still
//! computed from the same samples, so the image is unchanged.
//!
//! The state machine does no I/O and reads no clock: callers pass time in milliseconds.

#![forbid(unsafe_code)]

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};

pub mod simulate;

/// A bucket's coordinates: column `i` (x) and row `j` (y).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct BucketId {
    /// Column.
    pub i: u32,
    /// Row.
    pub j: u32,
}

impl BucketId {
    /// Bucket at column `i`, row `j`.
    pub fn new(i: u32, j: u32) -> Self {
        BucketId { i, j }
    }
}

impl std::fmt::Display for BucketId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "B({},{})", self.i, self.j)
    }
}

/// A lease: the right to render one bucket, fenced by its id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct LeaseId(pub u64);

/// Who holds a lease (a worker on a farm, a thread in one process).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct WorkerId(pub u64);

/// A granted lease.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lease {
    /// The lease id (send it back with junk and the result).
    pub id: LeaseId,
    /// The bucket to render.
    pub bucket: BucketId,
    /// Which of its pixel rows ([`Part::WHOLE`] unless the bucket is shared).
    pub part: Part,
}

/// Which pixel rows of its bucket a lease renders: band `index` of `of` equal bands of rows
/// (`of` = 1: the whole bucket). Part 0 sends the bucket's junk; the others only sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct Part {
    /// The band, from the top.
    pub index: u8,
    /// How many bands the bucket is cut into.
    pub of: u8,
}

impl Part {
    /// The whole bucket.
    pub const WHOLE: Part = Part { index: 0, of: 1 };

    /// True for the whole bucket.
    pub fn is_whole(self) -> bool {
        self.of <= 1
    }

    /// True for the part that renders the bucket's junk (part 0, or the whole bucket).
    pub fn sends_junk(self) -> bool {
        self.index == 0
    }

    /// The rows `[first, end)` of a bucket `height` pixels high that this part renders (relative
    /// to the bucket's top row). Bands differ in height by one row at most; together they cover
    /// every row once.
    pub fn rows(self, height: u32) -> (u32, u32) {
        let of = u64::from(self.of.max(1));
        let at = |k: u64| (u64::from(height) * k / of) as u32;
        (at(u64::from(self.index)), at(u64::from(self.index) + 1))
    }
}

/// When a bucket is cut into parts ([`Scheduler::set_sharing`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Sharing {
    /// Cut a bucket leased while fewer than this many buckets are left unleased (waiting or
    /// ready), counting the bucket itself.
    below: u32,
    /// Into this many parts.
    parts: u8,
}

/// Heavy buckets cut wherever they are leased ([`Scheduler::set_heavy_sharing`]).
#[derive(Clone, Copy, Debug)]
struct Heavy<J> {
    /// Cut a bucket whose work weighs more than this many times the mean of those leased before
    /// (or more than the mean times the buckets left per slot, when that is less).
    factor: u64,
    /// What an item of work weighs (its encoded bytes on a farm).
    weigh: fn(&J) -> u64,
    mean: HeavyMean,
}

/// At least this many buckets with work are leased before a bucket is judged heavy against
/// their mean (the first few are the frame's edge).
const HEAVY_AFTER: u64 = 8;

/// The heavy rule's running mean: the buckets with work leased from ready so far and their
/// total weight (the scheduler's, and [`simulate`]'s with costs as weights).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct HeavyMean {
    seen: u64,
    seen_weight: u64,
}

impl HeavyMean {
    /// Whether a bucket with work weighing `w`, leased with `unleased` buckets not yet leased
    /// and `slots` slots below which the tail is shared, is heavy: more than `factor` means, or
    /// more than the mean times the buckets left per slot (w / mean > min(factor, unleased /
    /// slots), kept in integers). A bucket that alone would outlast the work left for each slot
    /// is the one that ends the frame late. Counts it in the mean.
    pub(crate) fn judge(&mut self, w: u64, factor: u64, slots: u64, unleased: u64) -> bool {
        let bar = factor.saturating_mul(slots).min(unleased);
        let heavy = self.seen >= HEAVY_AFTER && w.saturating_mul(self.seen).saturating_mul(slots) > self.seen_weight.saturating_mul(bar);
        self.seen += 1;
        self.seen_weight = self.seen_weight.saturating_add(w);
        heavy
    }
}

/// Where a bucket is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BucketState {
    /// Waiting for its left or upper neighbour.
    Waiting,
    /// Ready to be handed out.
    Ready,
    /// Being rendered under a lease.
    Leased(LeaseId),
    /// Its result is in.
    Done,
}

/// Refusals. Every one leaves the state unchanged.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SchedError {
    /// The lease is unknown, already completed, or was revoked (fencing).
    #[error("lease {0:?} is not live (revoked, completed or unknown)")]
    StaleLease(LeaseId),
    /// A bucket outside the frame.
    #[error("bucket {0} is outside the {1}x{2} frame")]
    OutOfRange(BucketId, u32, u32),
    /// Junk may only go right and/or down from its bucket (to a bucket not yet done).
    #[error("junk from {from} to {to} would flow up or left, or to itself")]
    BadDestination {
        /// Sending bucket.
        from: BucketId,
        /// Destination.
        to: BucketId,
    },
    /// Work filed for a bucket that is already leased or done.
    #[error("bucket {0} no longer accepts work")]
    Closed(BucketId),
    /// The bucket's inbox was moved out, so the bucket cannot be issued again.
    #[error("the inbox of {0} was taken; it cannot be re-issued")]
    InboxTaken(BucketId),
    /// A result (or forwarding) for an early-leased bucket whose neighbours are not settled yet.
    #[error("{0} cannot complete before its left and upper neighbours are done")]
    NotFinal(BucketId),
    /// Only a final bucket whose junk is not committed yet may move to another worker.
    #[error("{0} cannot be stolen: it is not final, or its junk is already forwarded")]
    NotStealable(BucketId),
    /// Junk or forwarding under a lease of a bucket's pixel part other than part 0: the
    /// bucket's junk comes from part 0 only.
    #[error("lease {0:?} renders only pixels of its bucket (not part 0): it sends no junk")]
    PixelsOnly(LeaseId),
    /// A resumed frame's record is inconsistent at this bucket (done but not settled, settled
    /// before its neighbours, junk flowing up or left) or the scheduler has already started.
    #[error("cannot resume the frame at {0}: the journal does not describe a reachable state")]
    Unresumable(BucketId),
    /// A map of quiet buckets that does not fit the frame (wrong size, a quiet bucket holding
    /// filed work), or given once the frame has started.
    #[error("the quiet-bucket map does not fit the frame: {0}")]
    BadQuietMap(String),
}

#[derive(Debug)]
struct LeaseInfo<J> {
    bucket: BucketId,
    part: Part,
    worker: WorkerId,
    deadline_ms: u64,
    /// When the holder last made progress on this bucket ([`Scheduler::progress`]).
    progress_ms: u64,
    staged: Vec<(BucketId, J)>,
}

/// Counters for progress and statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SchedStats {
    /// Buckets done.
    pub done: u32,
    /// Buckets in the frame.
    pub total: u32,
    /// Leases granted.
    pub leases_granted: u64,
    /// Of those, leases of buckets not yet ready (early start).
    pub early_leases: u64,
    /// Leases revoked or expired (buckets re-issued).
    pub leases_revoked: u64,
    /// Junk items committed into later buckets.
    pub junk_committed: u64,
    /// Junk items dropped with a revoked lease, or sent again by a re-issued bucket whose junk
    /// had already been forwarded.
    pub junk_discarded: u64,
    /// Buckets whose junk was committed before their result (early forwarding).
    pub forwarded_early: u64,
    /// Messages refused because their lease was stale.
    pub fenced: u64,
    /// Final leases revoked for making no progress ([`Scheduler::set_stall_ttl`]); also counted
    /// in `leases_revoked`.
    pub leases_stalled: u64,
    /// Final buckets moved from a busy holder to an idle worker ([`Scheduler::steal`]); not
    /// counted in `leases_revoked`.
    pub leases_stolen: u64,
    /// Buckets done by an earlier run of the frame and restored ([`Scheduler::resume`]); also
    /// counted in `done`.
    pub restored: u32,
    /// Buckets cut into parts shared among workers ([`Scheduler::set_sharing`]).
    pub shared_buckets: u32,
    /// Of those, the ones cut outside the tail for their weight ([`Scheduler::set_heavy_sharing`]).
    pub heavy_shared: u32,
    /// Leases of parts other than part 0 granted (each renders some rows of a shared bucket).
    pub part_leases: u64,
    /// Buckets no primitive reaches ([`Scheduler::set_quiet`]): ready from the start.
    pub quiet: u32,
    /// Junk items dropped because their destination lies across a quiet bucket from their
    /// sender (geometry outside its primitive's bound).
    pub junk_outside_reach: u64,
    /// Parts of shared buckets finished by an earlier run of the frame and restored
    /// ([`Scheduler::resume_shared`]); their buckets are counted in `shared_buckets`.
    pub restored_parts: u32,
}

/// What a completed (or forwarded) lease changed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Completion {
    /// The bucket that is now done (or forwarded).
    pub bucket: BucketId,
    /// Buckets that became ready because of it.
    pub newly_ready: Vec<BucketId>,
    /// Junk items committed.
    pub committed: usize,
    /// Early leases whose buckets received committed junk (send them the new work).
    pub grown: Vec<LeaseId>,
    /// Early leases whose buckets became final (send their last work, then EOB).
    pub finalized: Vec<LeaseId>,
    /// The bucket is done: every part's result is in (always, for a bucket not shared). False
    /// after [`Scheduler::forward`].
    pub bucket_done: bool,
}

impl Completion {
    /// A completion that changed nothing but `bucket` (its junk was committed before).
    fn nothing(bucket: BucketId, bucket_done: bool) -> Self {
        Completion { bucket, newly_ready: Vec::new(), committed: 0, grown: Vec::new(), finalized: Vec::new(), bucket_done }
    }
}

/// The inclusive 2-D prefix sums of `value(i, j)` over an `nx × ny` grid, in an `(nx + 1) ×
/// (ny + 1)` array whose entry `(j + 1)·(nx + 1) + i + 1` sums the rectangle from (0, 0) to
/// (i, j) (row and column 0 are zero): any rectangle's sum in four lookups. The scheduler's
/// quiet buckets and the filer's map of what primitives reach both use it.
pub fn summed_area<T>(nx: usize, ny: usize, value: impl Fn(usize, usize) -> T) -> Vec<T>
where
    T: Copy + Default + std::ops::Add<Output = T> + std::ops::Sub<Output = T>,
{
    let w = nx + 1;
    let mut sums = vec![T::default(); w * (ny + 1)];
    for j in 0..ny {
        for i in 0..nx {
            sums[(j + 1) * w + i + 1] = value(i, j) + sums[j * w + i + 1] + sums[(j + 1) * w + i] - sums[j * w + i];
        }
    }
    sums
}

/// The scheduler for one frame. `J` is the work item type (primitives, shaded grids, or their
/// encoded bytes on a farm).
#[derive(Debug)]
pub struct Scheduler<J> {
    nx: u32,
    ny: u32,
    state: Vec<BucketState>,
    inbox: Vec<Vec<J>>,
    inbox_taken: Vec<bool>,
    /// The bucket's junk is committed (early forwarding, or its result): it no longer holds up
    /// its neighbours.
    forwarded: Vec<bool>,
    /// Buckets no primitive reaches ([`Self::set_quiet`]), and their 2-D prefix counts
    /// (`(nx + 1) × (ny + 1)`, empty when none is quiet) for testing a rectangle at once.
    quiet: Vec<bool>,
    quiet_prefix: Vec<u32>,
    ready: BinaryHeap<Reverse<(u32, u32, u32)>>,
    /// No bucket on a diagonal `i + j` below this one is Waiting: early start searches from here,
    /// so finding the next early bucket does not rescan the finished part of the frame (a
    /// 2560×1920 frame in 16² buckets has 19 200 of them).
    first_waiting_diagonal: u32,
    leases: BTreeMap<LeaseId, LeaseInfo<J>>,
    next_lease: u64,
    lease_ttl_ms: u64,
    /// How long a final lease may go without progress ([`Scheduler::set_stall_ttl`]).
    stall_ttl_ms: u64,
    /// Per bucket: how many of its leases were revoked for stalling (each doubles its allowance).
    stalls: Vec<u8>,
    /// Per bucket: how many parts it is cut into (0: not cut), and how many of them have no
    /// result yet.
    parts: Vec<u8>,
    parts_left: Vec<u8>,
    /// Parts other than part 0 of shared buckets, waiting for a lease: (i + j, j, i, index).
    spare_parts: BinaryHeap<Reverse<(u32, u32, u32, u8)>>,
    sharing: Option<Sharing>,
    heavy: Option<Heavy<J>>,
    /// Buckets waiting or ready (not leased, not done).
    unleased: u32,
    stats: SchedStats,
}

impl<J> Scheduler<J> {
    /// A frame of `nx × ny` buckets (at least 1×1); B(0,0) starts ready. `lease_ttl_ms` is how long
    /// a lease lives without a heartbeat (`u64::MAX` for never).
    pub fn new(nx: u32, ny: u32, lease_ttl_ms: u64) -> Self {
        let (nx, ny) = (nx.max(1), ny.max(1));
        let n = nx as usize * ny as usize;
        let mut s = Scheduler {
            nx,
            ny,
            state: vec![BucketState::Waiting; n],
            inbox: (0..n).map(|_| Vec::new()).collect(),
            inbox_taken: vec![false; n],
            forwarded: vec![false; n],
            quiet: vec![false; n],
            quiet_prefix: Vec::new(),
            ready: BinaryHeap::new(),
            first_waiting_diagonal: 0,
            leases: BTreeMap::new(),
            next_lease: 1,
            lease_ttl_ms,
            stall_ttl_ms: u64::MAX,
            stalls: vec![0; n],
            parts: vec![0; n],
            parts_left: vec![0; n],
            spare_parts: BinaryHeap::new(),
            sharing: None,
            heavy: None,
            unleased: n as u32,
            stats: SchedStats { total: n as u32, ..Default::default() },
        };
        s.make_ready(BucketId::new(0, 0));
        s
    }

    /// Buckets across.
    pub fn nx(&self) -> u32 {
        self.nx
    }
    /// Buckets down.
    pub fn ny(&self) -> u32 {
        self.ny
    }

    fn idx(&self, b: BucketId) -> usize {
        b.j as usize * self.nx as usize + b.i as usize
    }

    fn check(&self, b: BucketId) -> Result<usize, SchedError> {
        if b.i < self.nx && b.j < self.ny { Ok(self.idx(b)) } else { Err(SchedError::OutOfRange(b, self.nx, self.ny)) }
    }

    fn make_ready(&mut self, b: BucketId) {
        let k = self.idx(b);
        self.state[k] = BucketState::Ready;
        self.ready.push(Reverse((b.i + b.j, b.j, b.i)));
    }

    /// The state of a bucket.
    pub fn state(&self, b: BucketId) -> Result<BucketState, SchedError> {
        Ok(self.state[self.check(b)?])
    }

    /// Files initial work (primitives from the scene) into a bucket before it is leased.
    pub fn file(&mut self, b: BucketId, item: J) -> Result<(), SchedError> {
        let k = self.check(b)?;
        match self.state[k] {
            BucketState::Waiting | BucketState::Ready => {
                self.inbox[k].push(item);
                Ok(())
            }
            _ => Err(SchedError::Closed(b)),
        }
    }

    /// Marks the buckets no primitive reaches (`quiet[j·nx + i]`, from the filer: see the module
    /// doc) and readies every bucket that nothing can reach any more. Call it after filing and
    /// before any lease (and before [`Self::resume`]); a map of the wrong length, or a quiet
    /// bucket holding filed work, is refused and nothing changes.
    pub fn set_quiet(&mut self, quiet: &[bool]) -> Result<u32, SchedError> {
        if self.stats.leases_granted > 0 || self.stats.done > 0 {
            return Err(SchedError::BadQuietMap("the frame has started".into()));
        }
        if quiet.len() != self.state.len() {
            return Err(SchedError::BadQuietMap(format!("{} entries for {} buckets", quiet.len(), self.state.len())));
        }
        if let Some(k) = (0..quiet.len()).find(|&k| quiet[k] && !self.inbox[k].is_empty()) {
            return Err(SchedError::BadQuietMap(format!("{} holds filed work", self.bucket_at(k))));
        }
        self.quiet.copy_from_slice(quiet);
        let count = quiet.iter().filter(|&&q| q).count() as u32;
        self.stats.quiet = count;
        self.quiet_prefix.clear();
        if count > 0 {
            let (nx, ny) = (self.nx as usize, self.ny as usize);
            self.quiet_prefix = summed_area(nx, ny, |i, j| u32::from(quiet[j * nx + i]));
        }
        for k in 0..self.state.len() {
            let b = self.bucket_at(k);
            if self.state[k] == BucketState::Waiting && self.deps_done(b) {
                self.make_ready(b);
            }
        }
        Ok(count)
    }

    /// True when some bucket of the rectangle from `a` to `b` (inclusive, `a` up and left of
    /// `b`) is quiet.
    fn quiet_between(&self, a: BucketId, b: BucketId) -> bool {
        if self.quiet_prefix.is_empty() {
            return false;
        }
        let w = self.nx as usize + 1;
        let at = |i: u32, j: u32| self.quiet_prefix[j as usize * w + i as usize];
        at(b.i + 1, b.j + 1) + at(a.i, a.j) > at(a.i, b.j + 1) + at(b.i + 1, a.j)
    }

    fn bucket_at(&self, k: usize) -> BucketId {
        BucketId::new((k % self.nx as usize) as u32, (k / self.nx as usize) as u32)
    }

    /// ASK_BUCKET: leases the highest-priority ready bucket to `worker`, or `None` when no
    /// bucket is ready now.
    pub fn lease(&mut self, worker: WorkerId, now_ms: u64) -> Option<Lease> {
        self.lease_avoiding(worker, now_ms, |_| false)
    }

    /// [`Self::lease`], passing over ready buckets for which `avoid` is true (a bucket that
    /// failed on this worker before): they stay ready for another worker.
    pub fn lease_avoiding(&mut self, worker: WorkerId, now_ms: u64, avoid: impl Fn(BucketId) -> bool) -> Option<Lease> {
        self.lease_for(worker, now_ms, avoid, true)
    }

    /// [`Self::lease_avoiding`]; `take_parts` false leaves the spare parts of shared buckets to
    /// others (a worker with no free slot, which would only queue a part behind its own work).
    pub fn lease_for(&mut self, worker: WorkerId, now_ms: u64, avoid: impl Fn(BucketId) -> bool, take_parts: bool) -> Option<Lease> {
        // Parts of shared buckets first: their buckets went out before any bucket ready now.
        let mut passed_parts = Vec::new();
        let mut part = None;
        while let Some(Reverse(entry)) = take_parts.then(|| self.spare_parts.pop()).flatten() {
            let (_, j, i, index) = entry;
            let b = BucketId::new(i, j);
            if avoid(b) {
                passed_parts.push(entry);
                continue;
            }
            part = Some((b, index));
            break;
        }
        self.spare_parts.extend(passed_parts.into_iter().map(Reverse));
        if let Some((b, index)) = part {
            let of = self.parts[self.idx(b)];
            self.stats.part_leases += 1;
            return Some(self.grant_part(b, Part { index, of }, worker, now_ms));
        }
        let mut passed = Vec::new();
        let mut found = None;
        while let Some(Reverse(entry)) = self.ready.pop() {
            let (_, j, i) = entry;
            let b = BucketId::new(i, j);
            let k = self.idx(b);
            if self.state[k] != BucketState::Ready {
                continue; // stale heap entry
            }
            if avoid(b) {
                passed.push(entry);
                continue;
            }
            let part = self.part_zero(b);
            found = Some(self.grant(b, part, worker, now_ms));
            break;
        }
        self.ready.extend(passed.into_iter().map(Reverse));
        found
    }

    /// Early start: leases the highest-priority bucket that is still waiting (not ready, not
    /// leased). Its inbox may still grow, and it completes only once final. Callers try
    /// [`Self::lease`] first: ready buckets should not wait behind early ones.
    pub fn lease_early(&mut self, worker: WorkerId, now_ms: u64) -> Option<Lease> {
        let mut found = None;
        while found.is_none() && self.first_waiting_diagonal < self.nx + self.ny - 1 {
            let d = self.first_waiting_diagonal;
            // Bucket (i, j) with i + j = d, in order of j (the priority's tie-break).
            found = (d.saturating_sub(self.nx - 1)..=d.min(self.ny - 1)).map(|j| BucketId::new(d - j, j)).find(|&b| self.state[self.idx(b)] == BucketState::Waiting);
            if found.is_none() {
                self.first_waiting_diagonal += 1;
            }
        }
        let b = found?;
        // An early bucket is not final, so it is never cut; a cut one re-issued keeps its parts.
        let part = self.part_zero_of(b);
        let l = self.grant(b, part, worker, now_ms);
        self.stats.early_leases += 1;
        Some(l)
    }

    /// Sharing the frame's tail: a ready bucket leased while fewer than `below` buckets are
    /// left unleased (waiting or ready, this one included) is cut into `parts` bands of rows,
    /// each leased on its own ([`Part`]). `parts` ≤ 1 or `below` = 0 turns it off (the default).
    /// A farm passes its worker slots as `below`: once there are fewer buckets left than slots,
    /// the idle slots take parts of the last buckets instead of waiting for the frame's end.
    pub fn set_sharing(&mut self, below: u32, parts: u8) {
        self.sharing = (parts > 1 && below > 0).then_some(Sharing { below, parts });
    }

    /// Buckets not leased yet (waiting or ready): what the frame still has to hand out.
    pub fn unleased(&self) -> u32 {
        self.unleased
    }

    /// With sharing on ([`Self::set_sharing`]), also cut a bucket leased from ready anywhere in
    /// the frame when its work weighs more than the mean of the buckets with work leased from
    /// ready before it (at least 8 of them, `HEAVY_AFTER`) times `factor`, or times the buckets
    /// left per slot (unleased over the sharing's `below`), whichever is less: a bucket that
    /// alone would take longer than the work left for each slot ends the frame late (a bucket
    /// holding most of an object early on; at 32 workers, any bucket of a dense object past the
    /// frame's middle). At the tail's edge (as many left as slots) the bar is the mean itself.
    /// `weigh` gives an item's weight; `factor` 0 turns it off.
    pub fn set_heavy_sharing(&mut self, factor: u32, weigh: fn(&J) -> u64) {
        self.heavy = (factor > 0).then_some(Heavy { factor: u64::from(factor), weigh, mean: HeavyMean::default() });
    }

    /// Whether the work of bucket `k`, about to be leased from ready, is heavy; counts it in
    /// the mean.
    fn weigh_heavy(&mut self, k: usize) -> bool {
        let Some(h) = self.heavy.as_mut() else { return false };
        if self.inbox[k].is_empty() {
            return false;
        }
        let w: u64 = self.inbox[k].iter().map(h.weigh).sum();
        let slots = u64::from(self.sharing.map_or(0, |s| s.below));
        h.mean.judge(w, h.factor, slots, u64::from(self.unleased))
    }

    /// Part 0 of a bucket about to be leased from ready: cuts it now if sharing says so.
    fn part_zero(&mut self, b: BucketId) -> Part {
        let k = self.idx(b);
        let heavy = self.parts[k] == 0 && self.weigh_heavy(k);
        if self.parts[k] == 0
            && let Some(share) = self.sharing
            && (self.unleased < share.below || heavy)
            && !self.inbox_taken[k]
            // A bucket with no work (nothing filed or forwarded; leased from ready, so nothing
            // more can come) renders only its background: cutting it would cost leases and a
            // join for nothing.
            && !self.inbox[k].is_empty()
        {
            if heavy && self.unleased >= share.below {
                self.stats.heavy_shared += 1;
            }
            self.parts[k] = share.parts;
            self.parts_left[k] = share.parts;
            self.stats.shared_buckets += 1;
            for index in 1..share.parts {
                self.spare_parts.push(Reverse((b.i + b.j, b.j, b.i, index)));
            }
        }
        self.part_zero_of(b)
    }

    /// Part 0 of a bucket as it is cut (whole when not).
    fn part_zero_of(&self, b: BucketId) -> Part {
        match self.parts[self.idx(b)] {
            0 | 1 => Part::WHOLE,
            of => Part { index: 0, of },
        }
    }

    fn grant(&mut self, b: BucketId, part: Part, worker: WorkerId, now_ms: u64) -> Lease {
        let k = self.idx(b);
        if matches!(self.state[k], BucketState::Waiting | BucketState::Ready) {
            self.unleased -= 1;
        }
        let lease = self.grant_part(b, part, worker, now_ms);
        self.state[k] = BucketState::Leased(lease.id);
        lease
    }

    /// A lease of `part` of `b` (the bucket's state is the caller's: a part other than 0
    /// leaves it alone).
    fn grant_part(&mut self, b: BucketId, part: Part, worker: WorkerId, now_ms: u64) -> Lease {
        let id = LeaseId(self.next_lease);
        self.next_lease += 1;
        self.leases.insert(id, LeaseInfo { bucket: b, part, worker, deadline_ms: now_ms.saturating_add(self.lease_ttl_ms), progress_ms: now_ms, staged: Vec::new() });
        self.stats.leases_granted += 1;
        Lease { id, bucket: b, part }
    }

    /// The part of its bucket a live lease renders.
    pub fn part_of(&self, lease: LeaseId) -> Option<Part> {
        self.leases.get(&lease).map(|l| l.part)
    }

    /// True when the lease renders only pixels of a shared bucket (not part 0): it sends no
    /// junk and nothing waits for it but its bucket's result.
    fn pixels_only(&self, lease: LeaseId) -> bool {
        self.leases.get(&lease).is_some_and(|l| !l.part.sends_junk())
    }

    /// True when a live lease's bucket can receive no more work (its neighbours are done).
    pub fn is_final(&self, lease: LeaseId) -> bool {
        self.leases.get(&lease).is_some_and(|l| self.deps_done(l.bucket))
    }

    fn live(&mut self, lease: LeaseId) -> Result<&mut LeaseInfo<J>, SchedError> {
        if self.leases.contains_key(&lease) {
            // Re-borrow to satisfy the borrow checker without double lookup cost mattering.
            Ok(self.leases.get_mut(&lease).ok_or(SchedError::StaleLease(lease))?)
        } else {
            self.stats.fenced += 1;
            Err(SchedError::StaleLease(lease))
        }
    }

    /// ASK_PRIMS: the committed work of a leased bucket (kept until the bucket is done, so a
    /// re-issued bucket gets it again).
    pub fn inbox(&mut self, lease: LeaseId) -> Result<&[J], SchedError> {
        let b = self.live(lease)?.bucket;
        let k = self.idx(b);
        if self.inbox_taken[k] {
            return Err(SchedError::InboxTaken(b));
        }
        Ok(&self.inbox[k])
    }

    /// Moves the work of a leased bucket out (for in-process rendering, where a lease cannot be
    /// lost). The bucket can then no longer be re-issued.
    pub fn take_inbox(&mut self, lease: LeaseId) -> Result<Vec<J>, SchedError> {
        let b = self.live(lease)?.bucket;
        let k = self.idx(b);
        self.inbox_taken[k] = true;
        Ok(std::mem::take(&mut self.inbox[k]))
    }

    /// JUNK: stages an item for bucket `dest` under `lease`. `dest` must lie right of and/or below
    /// the leased bucket. Junk of a bucket whose junk was already forwarded (a re-issued bucket
    /// rendering again) is dropped: it was delivered once.
    pub fn stage(&mut self, lease: LeaseId, dest: BucketId, item: J) -> Result<(), SchedError> {
        self.check(dest)?;
        let info = self.live(lease)?;
        let from = info.bucket;
        if !info.part.sends_junk() {
            return Err(SchedError::PixelsOnly(lease));
        }
        if dest.i < from.i || dest.j < from.j || dest == from {
            return Err(SchedError::BadDestination { from, to: dest });
        }
        if self.quiet_between(from, dest) {
            self.stats.junk_outside_reach += 1;
            return Ok(());
        }
        let k = self.idx(from);
        if self.forwarded[k] {
            self.stats.junk_discarded += 1;
            return Ok(());
        }
        self.leases.get_mut(&lease).ok_or(SchedError::StaleLease(lease))?.staged.push((dest, item));
        Ok(())
    }

    /// The junk staged under a live lease so far: what [`Self::forward`] or [`Self::complete`]
    /// would commit now (a master journals it before committing it).
    pub fn staged(&self, lease: LeaseId) -> Option<&[(BucketId, J)]> {
        self.leases.get(&lease).map(|l| l.staged.as_slice())
    }

    /// Resumes a frame that an earlier run left unfinished (a restarted master): each `settled`
    /// bucket's junk is committed into its destinations as when it settled, the `done` buckets
    /// are done, and every other bucket is ready or waiting as its neighbours say. Call it on a
    /// fresh scheduler, with its initial work filed and before any lease. The record must be a
    /// state the scheduler can reach: every done bucket settled, every settled bucket's left and
    /// upper neighbours settled, junk flowing right or down; otherwise nothing changes. Returns
    /// the number of restored (done) buckets.
    pub fn resume(&mut self, settled: Vec<(BucketId, Vec<(BucketId, J)>)>, done: &[BucketId]) -> Result<u32, SchedError> {
        self.resume_shared(settled, done, &[])
    }

    /// [`Self::resume`] with the finished `parts` of shared buckets that were not done (a
    /// shared bucket's bands the earlier run had in): each such bucket stays cut as it was, and
    /// only its other parts are leased again — part 0 from ready as usual when it is missing, or,
    /// when part 0 is in, none (its junk is committed: the bucket must be settled) and the
    /// missing bands as spare parts. A part's bucket must be final and not done, its parts
    /// consistent (one count, each index once, one at least missing); otherwise nothing changes.
    pub fn resume_shared(&mut self, settled: Vec<(BucketId, Vec<(BucketId, J)>)>, done: &[BucketId], parts: &[(BucketId, Part)]) -> Result<u32, SchedError> {
        let n = self.state.len();
        if self.stats.leases_granted > 0 || self.stats.done > 0 {
            return Err(SchedError::Unresumable(BucketId::new(0, 0)));
        }
        let mut is_settled = vec![false; n];
        for (b, junk) in &settled {
            let k = self.check(*b)?;
            is_settled[k] = true;
            for (dest, _) in junk {
                self.check(*dest)?;
                if dest.i < b.i || dest.j < b.j || dest == b {
                    return Err(SchedError::BadDestination { from: *b, to: *dest });
                }
            }
        }
        // Final in the recorded state: its left and upper neighbours settled (or quiet).
        let was_final = |b: BucketId| {
            let settled_or_quiet = |k: usize| is_settled[k] || self.quiet[k];
            self.quiet[self.idx(b)]
                || ((b.i == 0 || settled_or_quiet(self.idx(BucketId::new(b.i - 1, b.j)))) && (b.j == 0 || settled_or_quiet(self.idx(BucketId::new(b.i, b.j - 1)))))
        };
        for (b, _) in &settled {
            if !was_final(*b) {
                return Err(SchedError::Unresumable(*b));
            }
        }
        let mut is_done = vec![false; n];
        for b in done {
            let k = self.check(*b)?;
            if !is_settled[k] {
                return Err(SchedError::Unresumable(*b));
            }
            is_done[k] = true;
        }
        // Per shared bucket: its part count and which of its parts are in.
        let mut cut: BTreeMap<BucketId, (u8, Vec<bool>)> = BTreeMap::new();
        for &(b, part) in parts {
            let k = self.check(b)?;
            // A bucket is cut only once final; part 0's result settles it.
            let reachable = part.of > 1 && part.index < part.of && !is_done[k] && was_final(b) && (part.index > 0 || is_settled[k]);
            let (of, seen) = cut.entry(b).or_insert_with(|| (part.of, vec![false; usize::from(part.of)]));
            if !reachable || *of != part.of || seen[usize::from(part.index)] {
                return Err(SchedError::Unresumable(b));
            }
            seen[usize::from(part.index)] = true;
        }
        if let Some((&b, _)) = cut.iter().find(|(_, (_, seen))| seen.iter().all(|&s| s)) {
            // Every part in but the bucket not done: its last result was never accepted.
            return Err(SchedError::Unresumable(b));
        }
        for (b, junk) in settled {
            let k = self.idx(b);
            self.forwarded[k] = true;
            self.stats.junk_committed += junk.len() as u64;
            for (dest, item) in junk {
                let d = self.idx(dest);
                if !is_done[d] {
                    self.inbox[d].push(item);
                }
            }
        }
        self.ready.clear();
        self.first_waiting_diagonal = 0;
        for k in 0..n {
            let b = self.bucket_at(k);
            if is_done[k] {
                self.state[k] = BucketState::Done;
                self.inbox[k] = Vec::new();
                self.stats.done += 1;
            } else if self.deps_done(b) {
                self.make_ready(b);
            } else {
                self.state[k] = BucketState::Waiting;
            }
        }
        self.stats.restored = self.stats.done;
        self.unleased = self.stats.total - self.stats.done;
        for (b, (of, seen)) in cut {
            let k = self.idx(b);
            let in_parts = seen.iter().filter(|&&s| s).count() as u8;
            self.parts[k] = of;
            self.parts_left[k] = of - in_parts;
            self.stats.shared_buckets += 1;
            self.stats.restored_parts += u32::from(in_parts);
            for index in (1..of).filter(|&i| !seen[usize::from(i)]) {
                self.spare_parts.push(Reverse((b.i + b.j, b.j, b.i, index)));
            }
            if seen[0] {
                // As after part 0's result in this run: leased by part 0, whose lease is gone
                // (a fresh id nothing was ever sent under, so anything under it is fenced).
                self.state[k] = BucketState::Leased(LeaseId(self.next_lease));
                self.next_lease += 1;
                self.unleased -= 1;
            }
        }
        Ok(self.stats.restored)
    }

    /// Number of items staged under a live lease.
    pub fn staged_len(&self, lease: LeaseId) -> Option<usize> {
        self.leases.get(&lease).map(|l| l.staged.len())
    }

    /// Progress deadlines: a final lease whose holder reports no progress on it for `ms` is
    /// revoked by [`Self::expire`] even though heartbeats keep its worker alive (a wedged render
    /// thread, a client that takes buckets and never renders them). Each such revocation of a
    /// bucket doubles its allowance, so a bucket that is merely slow is not revoked forever.
    /// `u64::MAX` (the default) turns this off.
    pub fn set_stall_ttl(&mut self, ms: u64) {
        self.stall_ttl_ms = ms;
    }

    /// The holder made progress on `lease` (asked for its work, sent junk, began or forwarded
    /// it; or the bucket just became final). Stale leases are ignored.
    pub fn progress(&mut self, lease: LeaseId, now_ms: u64) {
        if let Some(l) = self.leases.get_mut(&lease) {
            l.progress_ms = l.progress_ms.max(now_ms);
        }
    }

    /// When a final lease stalls (`None` for early leases, or with stalls off).
    fn stall_deadline(&self, l: &LeaseInfo<J>) -> Option<u64> {
        if self.stall_ttl_ms == u64::MAX || !self.deps_done(l.bucket) {
            return None;
        }
        let doubled = self.stall_ttl_ms.saturating_mul(1u64 << self.stalls[self.idx(l.bucket)].min(20));
        Some(l.progress_ms.saturating_add(doubled))
    }

    /// Heartbeat: extends every lease held by `worker`.
    pub fn heartbeat(&mut self, worker: WorkerId, now_ms: u64) {
        let ttl = self.lease_ttl_ms;
        for l in self.leases.values_mut().filter(|l| l.worker == worker) {
            l.deadline_ms = now_ms.saturating_add(ttl);
        }
    }

    /// Early forwarding: the holder of a final bucket has sent all of its junk (it has split,
    /// diced and shaded all its work; sampling and filtering remain). Commits the junk and
    /// settles the bucket for its neighbours, exactly as [`Self::complete`] would, but keeps the
    /// lease until the result. Forwarding a bucket again (a re-issued one) changes nothing.
    pub fn forward(&mut self, lease: LeaseId) -> Result<Completion, SchedError> {
        let b = self.live(lease)?.bucket;
        if self.pixels_only(lease) {
            return Err(SchedError::PixelsOnly(lease));
        }
        if !self.deps_done(b) {
            return Err(SchedError::NotFinal(b));
        }
        let k = self.idx(b);
        if self.forwarded[k] {
            return Ok(Completion::nothing(b, false));
        }
        let staged = std::mem::take(&mut self.leases.get_mut(&lease).ok_or(SchedError::StaleLease(lease))?.staged);
        self.stats.forwarded_early += 1;
        let mut c = self.settle(b, staged);
        c.bucket_done = false;
        Ok(c)
    }

    /// RESULT: completes a lease, commits its staged junk into the destination inboxes (unless
    /// [`Self::forward`] did), marks the bucket done and readies its right and lower neighbours
    /// when their other neighbour is settled too.
    ///
    /// For a shared bucket, each part's result completes that part; part 0's settles the bucket
    /// for its neighbours (its junk), and the bucket is done ([`Completion::bucket_done`]) with
    /// the last part's. Until then its state stays `Leased` (by part 0's lease, even once that
    /// one's result is in).
    pub fn complete(&mut self, lease: LeaseId) -> Result<Completion, SchedError> {
        let b = self.live(lease)?.bucket;
        if !self.deps_done(b) {
            return Err(SchedError::NotFinal(b));
        }
        let info = self.leases.remove(&lease).ok_or(SchedError::StaleLease(lease))?;
        let b = info.bucket;
        let k = self.idx(b);
        let bucket_done = if info.part.is_whole() {
            true
        } else {
            self.parts_left[k] = self.parts_left[k].saturating_sub(1);
            self.parts_left[k] == 0
        };
        if bucket_done {
            self.state[k] = BucketState::Done;
            self.inbox[k] = Vec::new(); // a finished bucket's work is freed at once
            self.stats.done += 1;
        }
        if !info.part.sends_junk() || self.forwarded[k] {
            self.stats.junk_discarded += info.staged.len() as u64;
            return Ok(Completion::nothing(b, bucket_done));
        }
        let mut c = self.settle(b, info.staged);
        c.bucket_done = bucket_done;
        Ok(c)
    }

    /// Commits a bucket's junk and settles it: neighbours whose other neighbour is settled too
    /// become ready (or, leased early, final).
    fn settle(&mut self, b: BucketId, staged: Vec<(BucketId, J)>) -> Completion {
        let k = self.idx(b);
        self.forwarded[k] = true;
        let committed = staged.len();
        let mut grown = Vec::new();
        for (dest, item) in staged {
            let k = self.idx(dest);
            self.inbox[k].push(item);
            if let BucketState::Leased(l) = self.state[k]
                && !grown.contains(&l)
            {
                grown.push(l);
            }
        }
        self.stats.junk_committed += committed as u64;
        let mut newly_ready = Vec::new();
        let mut finalized = Vec::new();
        for n in [BucketId::new(b.i + 1, b.j), BucketId::new(b.i, b.j + 1)] {
            if n.i < self.nx && n.j < self.ny && self.deps_done(n) {
                match self.state[self.idx(n)] {
                    BucketState::Waiting => {
                        self.make_ready(n);
                        newly_ready.push(n);
                    }
                    BucketState::Leased(l) => finalized.push(l),
                    _ => {}
                }
            }
        }
        Completion { bucket: b, newly_ready, committed, grown, finalized, bucket_done: true }
    }

    /// True when nothing more can arrive for `b`: its left and upper neighbours are settled
    /// (their junk committed; by induction so is every bucket up and left of them that can
    /// send it anything). A quiet bucket is always final, and a quiet neighbour counts as settled (module doc).
    fn deps_done(&self, b: BucketId) -> bool {
        let settled = |k: usize| self.forwarded[k] || self.quiet[k];
        self.quiet[self.idx(b)] || ((b.i == 0 || settled(self.idx(BucketId::new(b.i - 1, b.j)))) && (b.j == 0 || settled(self.idx(BucketId::new(b.i, b.j - 1)))))
    }

    /// True when a live lease's junk has been committed ([`Self::forward`]): anything it sends
    /// now is dropped.
    pub fn is_forwarded(&self, lease: LeaseId) -> bool {
        self.leases.get(&lease).is_some_and(|l| !l.part.sends_junk() || self.forwarded[self.idx(l.bucket)])
    }

    /// Revokes a lease (worker lost): drops its staged junk and makes its bucket ready again.
    pub fn revoke(&mut self, lease: LeaseId) -> Result<BucketId, SchedError> {
        self.live(lease)?;
        let info = self.leases.remove(&lease).ok_or(SchedError::StaleLease(lease))?;
        self.stats.junk_discarded += info.staged.len() as u64;
        self.stats.leases_revoked += 1;
        let b = info.bucket;
        if !info.part.sends_junk() {
            // A pixel part goes back to the shared bucket's spare parts.
            self.spare_parts.push(Reverse((b.i + b.j, b.j, b.i, info.part.index)));
            return Ok(b);
        }
        if self.inbox_taken[self.idx(b)] {
            // In-process leases never get here; keep the bucket leased-out forever rather than
            // hand out an empty inbox.
            return Err(SchedError::InboxTaken(b));
        }
        self.unleased += 1;
        if self.deps_done(b) {
            self.make_ready(b);
        } else {
            let k = self.idx(b);
            self.state[k] = BucketState::Waiting; // an early lease: it waits again
            self.first_waiting_diagonal = self.first_waiting_diagonal.min(b.i + b.j);
        }
        Ok(b)
    }

    /// Work stealing: moves a final bucket whose holder has not begun it (it is busy with other
    /// buckets) to `worker`, under a new lease. The old lease is fenced from now on and its staged
    /// junk is dropped: the new holder renders the bucket's whole inbox and sends it again. A
    /// bucket whose junk is already committed stays where it is (only its sampling is left, and
    /// nothing waits for that).
    pub fn steal(&mut self, lease: LeaseId, worker: WorkerId, now_ms: u64) -> Result<Lease, SchedError> {
        let b = self.live(lease)?.bucket;
        let k = self.idx(b);
        if !self.deps_done(b) || self.forwarded[k] || self.pixels_only(lease) {
            return Err(SchedError::NotStealable(b));
        }
        if self.inbox_taken[k] {
            return Err(SchedError::InboxTaken(b));
        }
        let info = self.leases.remove(&lease).ok_or(SchedError::StaleLease(lease))?;
        self.stats.junk_discarded += info.staged.len() as u64;
        self.stats.leases_stolen += 1;
        Ok(self.grant(b, info.part, worker, now_ms))
    }

    /// Revokes every lease of a worker (its stream closed). Returns the re-issued buckets.
    pub fn revoke_worker(&mut self, worker: WorkerId) -> Vec<BucketId> {
        let ids: Vec<LeaseId> = self.leases.iter().filter(|(_, l)| l.worker == worker).map(|(id, _)| *id).collect();
        ids.into_iter().filter_map(|id| self.revoke(id).ok()).collect()
    }

    /// The earliest deadline of a live lease (ms): [`Scheduler::expire`] has nothing to do
    /// before it.
    pub fn next_deadline_ms(&self) -> Option<u64> {
        self.leases.values().map(|l| self.stall_deadline(l).map_or(l.deadline_ms, |s| s.min(l.deadline_ms))).min()
    }

    /// Revokes every lease whose deadline is before `now_ms`, and every final lease stalled
    /// past its progress deadline ([`Self::set_stall_ttl`]). Returns (lease, bucket, stalled).
    pub fn expire(&mut self, now_ms: u64) -> Vec<(LeaseId, BucketId, bool)> {
        let due: Vec<(LeaseId, bool)> = self
            .leases
            .iter()
            .filter_map(|(id, l)| {
                let stalled = self.stall_deadline(l).is_some_and(|s| s < now_ms);
                (l.deadline_ms < now_ms || stalled).then_some((*id, stalled && l.deadline_ms >= now_ms))
            })
            .collect();
        let mut out = Vec::new();
        for (id, stalled) in due {
            if let Ok(b) = self.revoke(id) {
                if stalled {
                    let k = self.idx(b);
                    self.stalls[k] = self.stalls[k].saturating_add(1);
                    self.stats.leases_stalled += 1;
                }
                out.push((id, b, stalled));
            }
        }
        out
    }

    /// The bucket and holder of a live lease.
    pub fn lease_info(&self, lease: LeaseId) -> Option<(BucketId, WorkerId)> {
        self.leases.get(&lease).map(|l| (l.bucket, l.worker))
    }

    /// The live leases of `b`'s parts (a shared bucket's bands; the whole bucket's one lease
    /// otherwise), with their part and holder, in lease order.
    pub fn part_leases(&self, b: BucketId) -> Vec<(LeaseId, Part, WorkerId)> {
        self.leases.iter().filter(|(_, l)| l.bucket == b).map(|(&id, l)| (id, l.part, l.worker)).collect()
    }

    /// Number of live leases.
    pub fn live_leases(&self) -> usize {
        self.leases.len()
    }

    /// Number of buckets ready and not leased.
    pub fn ready_count(&self) -> usize {
        self.state.iter().filter(|s| **s == BucketState::Ready).count()
    }

    /// True when every bucket is done.
    pub fn is_finished(&self) -> bool {
        self.stats.done == self.stats.total
    }

    /// Counters.
    pub fn stats(&self) -> SchedStats {
        self.stats
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests;
