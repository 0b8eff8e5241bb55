//! Where work goes: [`file_prims`] files each primitive in the bucket holding the top-left
//! corner of its raster bound grown by the filter radius (swept over the shutter and widened
//! by the circle of confusion when blurred); a bucket forwards the pieces of a shaded grid that
//! reach later buckets to its [`BucketSink`].

use super::{FrameSetup, RenderStats, WorkItem};
use crate::geom::Prim;
use crate::math::Rect;
use crate::shaded::ShadedGrid;
use reyes_sched::BucketId;

/// Where a bucket sends what spills into later buckets.
pub trait BucketSink {
    /// Forwards `item` to bucket `dest` (right of and/or below the current bucket).
    fn forward(&mut self, dest: BucketId, item: WorkItem);
}

/// The bucket whose pixel rectangle holds the top-left corner of a filter-grown raster rectangle,
/// clamped into the crop window; `None` when the rectangle misses the crop window entirely.
pub fn home_bucket(setup: &FrameSetup, grown: &Rect) -> Option<BucketId> {
    let crop = setup.camera.crop_rect();
    if grown.is_empty() || !grown.overlaps(&crop) {
        return None;
    }
    let (nx, ny) = setup.bucket_counts();
    let bs = setup.bucket_size.max(1) as f32;
    let fx = ((grown.min.x - crop.min.x) / bs).floor();
    let fy = ((grown.min.y - crop.min.y) / bs).floor();
    // Clamp in float first: a huge or negative coordinate must not wrap an integer.
    let i = fx.clamp(0.0, (nx - 1) as f32) as u32;
    let j = fy.clamp(0.0, (ny - 1) as f32) as u32;
    Some(BucketId::new(i, j))
}

/// Where a primitive goes: its home bucket, the first bucket (it straddles the eye plane and
/// must be split before its raster bound is known), or nowhere (culled).
pub(super) fn route(setup: &FrameSetup, prim: &Prim) -> Route {
    let attrs = &setup.attrs[prim.attr as usize];
    if attrs.lod.is_some_and(|w| w.is_hidden()) {
        return Route::Cull;
    }
    let b = prim.bound_over(attrs, setup.motion.get(prim.key.id));
    if b.is_empty() || !b.is_finite() || setup.camera.outside_depth_or_planes(&b) {
        return Route::Cull;
    }
    match setup.camera.raster_bound(&b) {
        // Straddling the eye plane: only its part in front of the near plane can be seen. When
        // that part's raster bound misses the image the piece is invisible (a ground plane's
        // pieces beside and behind the camera); otherwise it must be split.
        None => {
            let (rx, ry) = setup.hider.filter.radius();
            match setup.camera.raster_bound_in_front(&b) {
                Some(r) if !setup.camera.overlaps_crop(&r.grown(rx, ry)) => Route::Cull,
                _ => Route::EyePlane,
            }
        }
        // A raster bound that overflowed (extreme projections) cannot be filed or diced: treat
        // it like the eye plane, so the piece is split a bounded number of times, then diced as
        // it is (non-finite micropolygons dropped).
        Some(r) if !(r.min.is_finite() && r.max.is_finite()) => Route::EyePlane,
        Some(r) => {
            // Depth of field: the circle of confusion over the bound's depths widens it.
            let r = match setup.hider.blur.and_then(|b| b.lens) {
                Some(lens) => {
                    let (cx, cy) = lens.max_radius_over(b.min.z.max(crate::camera::EYE_EPSILON), b.max.z);
                    r.grown(cx, cy)
                }
                None => r,
            };
            let (rx, ry) = setup.hider.filter.radius();
            match home_bucket(setup, &r.grown(rx, ry)) {
                // Its grids' depths come from dicing and transforming, which round: the cut is
                // lowered by a ten-thousandth of the bound's largest coordinate.
                Some(h) => Route::Home(h, r, b.min.z - 1e-4 * b.min.abs().max(b.max.abs()).max_element()),
                None => Route::Cull,
            }
        }
    }
}

pub(super) enum Route {
    Cull,
    EyePlane,
    /// The bucket to file in, the raster bound (before the filter's growth) and a depth its
    /// grids cannot be nearer than (occlusion culling).
    Home(BucketId, Rect, f32),
}

/// What filing a frame's primitives found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Filing {
    /// Primitives culled (outside the view, hidden by level of detail).
    pub culled: u64,
    /// Splits made while filing (of primitives whose bound covers many buckets).
    pub splits: u64,
    /// Per bucket (`j·nx + i`): true when no kept primitive can reach it, so nothing can ever be
    /// forwarded to it ([`reyes_sched::Scheduler::set_quiet`]).
    pub quiet: Vec<bool>,
}

/// Files primitives into the buckets holding the top-left corner of their filter-grown raster
/// bound; calls `file(bucket, item)` for each kept primitive. Primitives reaching the eye plane
/// go to the first bucket, which splits them.
///
/// Also maps the buckets no primitive reaches: a primitive's pieces and grids stay inside its
/// raster bound, so the buckets its grids can be forwarded to lie in the rectangle of buckets
/// that bound (grown by the filter's and the hider's reach, and a pixel for rounding) covers.
/// Eye-plane primitives may go anywhere once split, and a delayed archive's contents anywhere
/// right of and below its home bucket.
///
/// A primitive whose bound covers more than [`PRESPLIT_BUCKETS`] buckets is split here, as its
/// home bucket would split it (the same decision, the same children), and its pieces filed
/// instead: a ground plane's box covers the whole frame, but its pieces' bounds leave the sky
/// quiet. The pieces made here are capped at [`PRESPLIT_PER_BUCKET`] per bucket, so memory
/// stays what the buckets would hold.
pub fn file_prims(setup: &FrameSetup, prims: Vec<Prim>, mut file: impl FnMut(BucketId, WorkItem)) -> Filing {
    let (nx, ny) = setup.bucket_counts();
    let mut reach = ReachMap::new(nx, ny);
    let mut filing = Filing::default();
    let mut budget = if setup.limits.quiet_buckets { u64::from(nx) * u64::from(ny) * PRESPLIT_PER_BUCKET } else { 0 };
    // Pieces still to file, each with the bucket its parent was filed in (pieces never go up
    // or left of it, as in a bucket); first in, first out, so the budget splits every big
    // primitive a level at a time rather than the first one finely.
    let mut queue: std::collections::VecDeque<(Prim, BucketId)> = prims.into_iter().map(|p| (p, BucketId::new(0, 0))).collect();
    let mut children = Vec::new();
    while let Some((p, floor)) = queue.pop_front() {
        match route(setup, &p) {
            Route::Cull => filing.culled += 1,
            Route::EyePlane => {
                reach.add(BucketId::new(0, 0), BucketId::new(nx - 1, ny - 1));
                file(BucketId::new(0, 0), WorkItem::Prim(p));
            }
            Route::Home(home, raster, _) => {
                let b = not_earlier(home, floor);
                let archive = matches!(p.shape, crate::geom::Shape::Archive { .. });
                let last = if archive { BucketId::new(nx - 1, ny - 1) } else { last_bucket(setup, &reach_rect(setup, &raster)) };
                let last = not_earlier(last, b);
                let covers = u64::from(last.i - b.i + 1) * u64::from(last.j - b.j + 1);
                if !archive
                    && covers > PRESPLIT_BUCKETS
                    && budget > 0
                    && p.key.depth() < setup.limits.max_split_depth
                    && p.decide(&setup.camera, &setup.attrs[p.attr as usize], setup.limits.grid_size) == crate::geom::Decision::Split
                {
                    children.clear();
                    p.split(&setup.camera, &mut children);
                    filing.splits += 1;
                    budget = budget.saturating_sub(children.len() as u64);
                    queue.extend(children.drain(..).map(|c| (c, b)));
                    continue;
                }
                reach.add(b, last);
                file(b, WorkItem::Prim(p));
            }
        }
    }
    filing.quiet = if setup.limits.quiet_buckets { reach.quiet() } else { vec![false; reach.nx * reach.ny] };
    filing
}

/// Buckets a primitive's bound may cover before the filer splits it ([`file_prims`]).
pub const PRESPLIT_BUCKETS: u64 = 4;

/// Pieces the filer may make per bucket of the frame ([`file_prims`]).
pub const PRESPLIT_PER_BUCKET: u64 = 4;

/// A primitive's raster bound grown by everything that lets its grids reach further: the pixel
/// filter, the hider's sample margin (as [`micropolygon_reach`] cuts pieces by) and a pixel.
fn reach_rect(setup: &FrameSetup, raster: &Rect) -> Rect {
    let (rx, ry) = setup.hider.filter.radius();
    let (mx, my) = crate::hider::reach_margin(&setup.hider.filter);
    raster.grown(rx.max(mx) + 1.0, ry.max(my) + 1.0)
}

/// Which buckets some primitive reaches: rectangles added as a 2-D difference array, so a
/// primitive costs the same whatever the size of its bound.
struct ReachMap {
    nx: usize,
    ny: usize,
    diff: Vec<i64>,
}

impl ReachMap {
    fn new(nx: u32, ny: u32) -> Self {
        let (nx, ny) = (nx as usize, ny as usize);
        ReachMap { nx, ny, diff: vec![0; (nx + 1) * (ny + 1)] }
    }

    /// Marks the buckets from `a` to `b` (inclusive; `a` up and left of `b`, both in the frame).
    fn add(&mut self, a: BucketId, b: BucketId) {
        let w = self.nx + 1;
        let (i0, j0, i1, j1) = (a.i as usize, a.j as usize, b.i as usize + 1, b.j as usize + 1);
        self.diff[j0 * w + i0] += 1;
        self.diff[j0 * w + i1] -= 1;
        self.diff[j1 * w + i0] -= 1;
        self.diff[j1 * w + i1] += 1;
    }

    /// Per bucket, true when nothing reaches it.
    fn quiet(self) -> Vec<bool> {
        let w = self.nx + 1;
        // A bucket's count is the sum of the difference array up to it.
        let counts = reyes_sched::summed_area(self.nx, self.ny, |i, j| self.diff[j * w + i]);
        (0..self.nx * self.ny).map(|k| counts[(k / self.nx + 1) * w + k % self.nx + 1] == 0).collect()
    }
}

/// The raster rows `(top, bottom)` whose pixels a work item can change in the bucket it is
/// filed in, or `None` when that is not known before rendering it (any row): a primitive's
/// raster bound (over the shutter, widened by the circle of confusion) grown by the filter's
/// radius and a pixel, as [`BucketRenderer`](super::BucketRenderer) culls a shared bucket's
/// band by; a shaded grid's bound grown by the filter's radius and two pixels more (a band
/// samples the strata a pixel beyond its filter's reach, and whole strata). Primitives at the
/// eye plane, delayed archives (their contents may stray from their bound) and blurred grids
/// (their bound is the first key's, unlensed) may reach any row. A master uses it to send a
/// band of a shared bucket only what can change its rows ([`reaches_band`]).
pub fn reach_rows(setup: &FrameSetup, item: &WorkItem) -> Option<(f32, f32)> {
    let (rx, ry) = setup.hider.filter.radius();
    match item {
        WorkItem::Prim(p) if matches!(p.shape, crate::geom::Shape::Archive { .. }) => None,
        WorkItem::Prim(p) => match route(setup, p) {
            Route::Home(_, raster, _) => {
                let reach = raster.grown(rx + 1.0, ry + 1.0);
                Some((reach.min.y, reach.max.y))
            }
            Route::Cull | Route::EyePlane => None,
        },
        WorkItem::Grid(g) if g.blur.is_some() => None,
        WorkItem::Grid(g) => Some((g.bound.min.y - ry - 3.0, g.bound.max.y + ry + 3.0)),
    }
}

/// True when an item reaching rows `reach` ([`reach_rows`]) may change pixels of the rows
/// `[first, end)` of a band.
pub fn reaches_band(reach: Option<(f32, f32)>, (first, end): (u32, u32)) -> bool {
    reach.is_none_or(|(top, bottom)| !(bottom < first as f32 || top > end as f32))
}

/// Where a piece routed to `home` goes from `bucket`: never up or left, so a piece whose bound
/// pokes (by rounding) into an earlier bucket stays here.
pub(super) fn not_earlier(home: BucketId, bucket: BucketId) -> BucketId {
    BucketId::new(home.i.max(bucket.i), home.j.max(bucket.j))
}

/// Forwards a shaded grid to every later bucket whose sample region it touches: to each, only
/// the rectangle of micropolygons (in grid rows and columns) that can reach that region, so a
/// grid that grazes a bucket costs that bucket, and the farm's junk, a few rows rather than the
/// whole grid. Sampling a piece gives the same samples as sampling the whole grid there: the
/// micropolygons left out cannot cover the region's samples, and the piece keeps its
/// micropolygons' numbers for tie-breaks.
pub(super) fn forward_pieces(setup: &FrameSetup, bucket: BucketId, sg: &ShadedGrid, mp_bounds: &mut Vec<Rect>, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
    let (rx, ry) = setup.hider.filter.radius();
    let grown = sg.bound.grown(rx, ry);
    let Some(first) = home_bucket(setup, &grown) else { return };
    let last = last_bucket(setup, &grown);
    let BucketId { i: i0, j: j0 } = not_earlier(first, bucket);
    if (i0, j0) == (last.i, last.j) && (i0, j0) == (bucket.i, bucket.j) {
        return;
    }
    let (mx, my) = micropolygon_reach(setup, sg, mp_bounds);
    for j in j0..=last.j {
        for i in i0..=last.i {
            let dest = BucketId::new(i, j);
            if dest == bucket {
                continue;
            }
            let (x0, y0, x1, y1) = setup.bucket_pixels(dest);
            let area = [x0 as f32 - mx, y0 as f32 - my, x1 as f32 + mx, y1 as f32 + my];
            if let Some(piece) = cut_piece(sg, mp_bounds, area) {
                stats.grids_forwarded += 1;
                stats.micropolygons_forwarded += u64::from(piece.nu) * u64::from(piece.nv);
                sink.forward(dest, WorkItem::Grid(piece));
            }
        }
    }
}

/// Fills `mp_bounds` with each micropolygon's raster bound (once for all destinations; culled
/// ones get an empty one) and returns how far (x, y) around a bucket's pixels a micropolygon
/// must reach to be sampled there: the hider samples the bucket grown by the filter's reach, and
/// an eighth of a pixel more absorbs rounding (the hider tests positions relative to the
/// region's corner). Taking a micropolygon too many never changes a sample; one too few would.
fn micropolygon_reach(setup: &FrameSetup, sg: &ShadedGrid, mp_bounds: &mut Vec<Rect>) -> (f32, f32) {
    let (nu, nv) = (sg.nu as usize, sg.nv as usize);
    mp_bounds.clear();
    mp_bounds.extend((0..nu * nv).map(|m| if sg.is_visible(m) { sg.micropolygon_bound(m % nu, m / nu) } else { Rect::EMPTY }));
    let (mx, my) = crate::hider::reach_margin(&setup.hider.filter);
    (mx + 0.125, my + 0.125)
}

/// The micropolygons of `sg` (row-major bounds `mp_bounds`) that can reach the pixel area
/// `[x0, y0, x1, y1]`, as the smallest rectangle of grid rows and columns holding them: the
/// whole grid, a piece of it ([`ShadedGrid::piece_into`]), or `None` when none can.
fn cut_piece(sg: &ShadedGrid, mp_bounds: &[Rect], [x0, y0, x1, y1]: [f32; 4]) -> Option<ShadedGrid> {
    let (nu, nv) = (sg.nu as usize, sg.nv as usize);
    let (mut u0, mut u1, mut v0, mut v1) = (usize::MAX, 0, usize::MAX, 0);
    for (m, r) in mp_bounds.iter().enumerate() {
        // Closed-interval overlap; false for an empty (culled) or non-finite bound.
        if r.max.x >= x0 && r.min.x <= x1 && r.max.y >= y0 && r.min.y <= y1 {
            let (iu, iv) = (m % nu, m / nu);
            (u0, u1, v0, v1) = (u0.min(iu), u1.max(iu + 1), v0.min(iv), v1.max(iv + 1));
        }
    }
    if u0 >= u1 || v0 >= v1 {
        return None;
    }
    if (u0, u1, v0, v1) == (0, nu, 0, nv) {
        return Some(sg.clone());
    }
    let mut p = ShadedGrid { pos: Vec::new(), ci: Vec::new(), oi: Vec::new(), aov: Vec::new(), visible: Vec::new(), blur: None, ..*sg };
    sg.piece_into((u0 as u32, u1 as u32), (v0 as u32, v1 as u32), &mut p);
    Some(p)
}

/// Forwards a blurred grid along a chain instead of to every bucket it reaches at once.
///
/// A moving, defocused grid can reach dozens of buckets; a copy for each, all held until those
/// buckets run, was most of a blurred frame's memory. Along the chain each bucket passes on
/// only what the buckets after it need: right, to the next bucket of its row that needs any of
/// the grid, what the rest of the row needs; and, when it *leads* (the bucket the grid was
/// shaded in, and each bucket the chain enters a row at), down, to the first bucket below that
/// needs any of it, what the rows below need. Every bucket the grid reaches gets it exactly once
/// (from the left, or as its row's leader from above), with the same micropolygons that
/// [`forward_pieces`] would send it or more (those cannot change its samples), numbered as
/// diced; and a grid is held in at most two places at once per bucket passed.
pub(super) fn forward_chained(setup: &FrameSetup, bucket: BucketId, sg: &ShadedGrid, leads: bool, mp_bounds: &mut Vec<Rect>, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
    let (rx, ry) = setup.hider.filter.radius();
    let grown = sg.bound.grown(rx, ry);
    if home_bucket(setup, &grown).is_none() {
        return;
    }
    let last = last_bucket(setup, &grown);
    let right = bucket.i < last.i;
    let down = leads && bucket.j < last.j;
    if !right && !down {
        return;
    }
    let (mx, my) = micropolygon_reach(setup, sg, mp_bounds);
    let (bx0, by0, _, by1) = setup.bucket_pixels(bucket);
    let (_, _, ex1, ey1) = setup.bucket_pixels(last);
    let mut send = |area: [f32; 4], after: BucketId, leads: bool, stats: &mut RenderStats| {
        let Some(mut piece) = cut_piece(sg, mp_bounds, area) else { return };
        // The first bucket from `after` on (right, and for a leader down) that the piece can
        // reach: the buckets before it need none of it. Passed right, it stays in its row.
        let first = home_bucket(setup, &piece.bound.grown(rx, ry)).unwrap_or(after);
        let dest = BucketId::new(first.i.max(after.i), if leads { first.j.max(after.j) } else { after.j });
        if let Some(b) = piece.blur.as_deref_mut() {
            b.leads = leads;
        }
        stats.grids_forwarded += 1;
        stats.micropolygons_forwarded += u64::from(piece.nu) * u64::from(piece.nv);
        sink.forward(dest, WorkItem::Grid(piece));
    };
    if right {
        let (x0, ..) = setup.bucket_pixels(BucketId::new(bucket.i + 1, bucket.j));
        send([x0 as f32 - mx, by0 as f32 - my, ex1 as f32 + mx, by1 as f32 + my], BucketId::new(bucket.i + 1, bucket.j), false, stats);
    }
    if down {
        let (_, y0, ..) = setup.bucket_pixels(BucketId::new(bucket.i, bucket.j + 1));
        send([bx0 as f32 - mx, y0 as f32 - my, ex1 as f32 + mx, ey1 as f32 + my], BucketId::new(bucket.i, bucket.j + 1), true, stats);
    }
}

/// The bucket holding the bottom-right corner of a rectangle, clamped into the frame.
pub(super) fn last_bucket(setup: &FrameSetup, r: &Rect) -> BucketId {
    let crop = setup.camera.crop_rect();
    let (nx, ny) = setup.bucket_counts();
    let bs = setup.bucket_size.max(1) as f32;
    // A rectangle ending exactly on a bucket edge does not reach the next bucket's pixels.
    let fx = ((r.max.x - crop.min.x) / bs).ceil() - 1.0;
    let fy = ((r.max.y - crop.min.y) / bs).ceil() - 1.0;
    BucketId::new(fx.clamp(0.0, (nx - 1) as f32) as u32, fy.clamp(0.0, (ny - 1) as f32) as u32)
}
