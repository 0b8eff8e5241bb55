//! Point clouds: what RSL `bake3d()` writes and `texture3d()` reads back (PRMan's shadeops, with
//! the conventions of Aqsis 1.8, whose example scenes use them; docs/shading.md).
//!
//! - **Points.** Each baked point has a position and a normal (in the `coordsystem` the call
//!   names, "world" by default), a radius (the disk it stands for) and the values of the
//!   channels the call names (`"Cl", Cl`: a colour is three floats).
//! - **Baking.** A frame gathers every `bake3d` call's points per file name, from any number of
//!   threads, in [`PointClouds`]. At the frame's end ([`PointClouds::write_baked`]) each file's
//!   points are merged into one channel layout (channels in name order), sorted by their floats'
//!   bits and exact duplicates dropped (a grid shaded twice bakes the same points twice), so the
//!   file is the same bytes whatever the thread count or bucket order. It is written beside its
//!   final name and renamed into place ([`crate::staged`]).
//! - **The file.** Our own format ([`PointCloud::to_bytes`]): PRMan's `.ptc` is undocumented and
//!   Aqsis writes it through partio's reverse-engineered reader and writer; a header, the
//!   channels' names and widths, then the points as little-endian floats is all a lookup needs.
//! - **Lookups.** A file is read once per frame on its first `texture3d` ([`PointClouds::get`],
//!   found where textures are, fetched from a farm job's files like them) into a
//!   [`CloudIndex`]: a k-d tree over the positions (the `kiddo` crate). A lookup blends the 4
//!   nearest points as Aqsis does: each weighs `max(0, N·Nᵢ) · exp(-1.3 d² / rᵢ²)`, the weights
//!   normalised; where every weight is 0 (no point faces the same way, or all lie more than about
//!   8 radii away, where the exponential underflows) the result is 0.

use crate::shadow::FilePlaces;
use glam::Vec3;
use kiddo::SquaredEuclidean;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use std::collections::{BTreeMap, BTreeSet};
use std::num::NonZero;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"REYESPTC";
/// The format's version (after the magic).
pub const VERSION: u32 = 1;
/// Floats every point has before its channels: position, normal, radius.
pub const FIXED: usize = 7;
/// The widest channel (a matrix).
pub const MAX_WIDTH: u32 = 16;
/// Points a lookup blends (Aqsis's choice: about the least a surface of quadrilaterals allows).
pub const NEAREST: usize = 4;
/// How fast a point's weight falls with distance in radii (Aqsis's eyeballed constant).
const INVERSE_WIDTH_SQUARED: f32 = 1.3;
/// Most channels and longest channel name a file may declare (a corrupt count is refused
/// before anything is allocated for it).
const MAX_CHANNELS: u32 = 1024;
const MAX_NAME: u32 = 1024;

/// Why a point cloud could not be read or written. Each names the file.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PointCloudError {
    /// Reading failed or the file is not a point cloud of ours.
    #[error("cannot read point cloud {path}: {message}")]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// Writing failed.
    #[error("cannot write point cloud {path}: {message}")]
    Write {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// A channel of data every point carries: its name and how many floats it takes.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Channel {
    /// The name the shader gave (`"Cl"`).
    pub name: String,
    /// Floats: 1 (float), 3 (point, vector, normal, colour), 16 (matrix).
    pub width: u32,
}

/// Points with their channels, as a file holds them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// The channels, in the order each point's values follow its fixed floats.
    pub channels: Vec<Channel>,
    /// Per point [`PointCloud::stride`] floats: position (3), normal (3), radius, then each
    /// channel's values.
    pub data: Vec<f32>,
}

impl PointCloud {
    /// Floats per point.
    pub fn stride(&self) -> usize {
        stride_of(&self.channels)
    }
    /// Points held.
    pub fn len(&self) -> usize {
        self.data.len() / self.stride()
    }
    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Point `i`'s floats.
    pub fn point(&self, i: usize) -> &[f32] {
        let s = self.stride();
        &self.data[i * s..(i + 1) * s]
    }
    /// Where channel `name`'s values start in a point's floats, and its width.
    pub fn channel(&self, name: &str) -> Option<(usize, usize)> {
        let mut offset = FIXED;
        for c in &self.channels {
            if c.name == name {
                return Some((offset, c.width as usize));
            }
            offset += c.width as usize;
        }
        None
    }

    /// The file's bytes: `MAGIC`, then little-endian `u32` version, `u32` channel count, per
    /// channel a `u32` name length, the name (UTF-8) and a `u32` width, then a `u64` point count
    /// and the points' floats (`f32`, [`PointCloud::stride`] per point).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(32 + self.data.len() * 4);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(self.channels.len() as u32).to_le_bytes());
        for c in &self.channels {
            out.extend_from_slice(&(c.name.len() as u32).to_le_bytes());
            out.extend_from_slice(c.name.as_bytes());
            out.extend_from_slice(&c.width.to_le_bytes());
        }
        out.extend_from_slice(&(self.len() as u64).to_le_bytes());
        for v in &self.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads the bytes [`PointCloud::to_bytes`] writes; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<PointCloud, PointCloudError> {
        let bad = |message: String| PointCloudError::Read {
            path: path.to_path_buf(),
            message,
        };
        let mut r = Reader { bytes, at: 0 };
        if r.take(MAGIC.len())
            .ok_or_else(|| bad("too short to be a point cloud".into()))?
            != MAGIC
        {
            return Err(bad("not a point cloud of ours (bad magic)".into()));
        }
        let truncated = || bad("truncated header".into());
        let version = r.u32().ok_or_else(truncated)?;
        if version != VERSION {
            return Err(bad(format!(
                "format version {version}; this renderer reads {VERSION}"
            )));
        }
        let count = r.u32().ok_or_else(truncated)?;
        if count > MAX_CHANNELS {
            return Err(bad(format!("{count} channels (at most {MAX_CHANNELS})")));
        }
        let mut channels = Vec::with_capacity(count as usize);
        for _ in 0..count {
            let len = r.u32().ok_or_else(truncated)?;
            if len > MAX_NAME {
                return Err(bad(format!("a channel name of {len} bytes")));
            }
            let name = std::str::from_utf8(r.take(len as usize).ok_or_else(truncated)?)
                .map_err(|_| bad("a channel name is not UTF-8".into()))?
                .to_string();
            let width = r.u32().ok_or_else(truncated)?;
            if width == 0 || width > MAX_WIDTH {
                return Err(bad(format!(
                    "channel \"{name}\" is {width} floats wide (1 to {MAX_WIDTH})"
                )));
            }
            channels.push(Channel { name, width });
        }
        let points = r.u64().ok_or_else(truncated)?;
        let floats = (points as u128) * stride_of(&channels) as u128;
        let rest = (bytes.len() - r.at) as u128;
        if floats * 4 != rest {
            return Err(bad(format!(
                "{points} points need {} bytes of data, the file has {rest}",
                floats * 4
            )));
        }
        let data = bytes[r.at..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Ok(PointCloud { channels, data })
    }

    /// Reads a file.
    pub fn read(path: &Path) -> Result<PointCloud, PointCloudError> {
        let bytes = std::fs::read(path).map_err(|e| PointCloudError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        PointCloud::from_bytes(&bytes, path)
    }

    /// Writes a file atomically (beside its name, then renamed).
    pub fn write(&self, path: &Path) -> Result<(), PointCloudError> {
        let err = |e: std::io::Error| PointCloudError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let bytes = self.to_bytes();
        crate::staged::write_then_rename(
            path,
            |partial| std::fs::write(partial, &bytes).map_err(err),
            err,
        )
    }
}

fn stride_of(channels: &[Channel]) -> usize {
    FIXED + channels.iter().map(|c| c.width as usize).sum::<usize>()
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.bytes.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(s)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        let b = self.take(8)?;
        let mut a = [0; 8];
        a.copy_from_slice(b);
        Some(u64::from_le_bytes(a))
    }
}

/// A point cloud ready for lookups: the points and a k-d tree over their positions.
pub struct CloudIndex {
    /// The points.
    pub cloud: PointCloud,
    /// Over the points with finite positions; items are indices into `points`.
    tree: ImmutableKdTree<f32, u32, 3, 32>,
    /// The point index of each tree item (points with a non-finite position are left out).
    points: Vec<u32>,
}

impl std::fmt::Debug for CloudIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CloudIndex")
            .field("channels", &self.cloud.channels)
            .field("points", &self.points.len())
            .finish()
    }
}

impl CloudIndex {
    /// Indexes `cloud`.
    pub fn new(cloud: PointCloud) -> CloudIndex {
        let mut positions = Vec::new();
        let mut points = Vec::new();
        for i in 0..cloud.len() {
            let p = &cloud.point(i)[..3];
            if p.iter().all(|v| v.is_finite()) && i <= u32::MAX as usize {
                positions.push([p[0], p[1], p[2]]);
                points.push(i as u32);
            }
        }
        let tree = ImmutableKdTree::new_from_slice(&positions);
        CloudIndex {
            cloud,
            tree,
            points,
        }
    }

    /// Blends the channels at `(offset, width)` of the [`NEAREST`] points to `p` facing `n`
    /// (both in the cloud's space) into `out` (the widths summed). Returns false, leaving `out`
    /// at 0, when the cloud has no point or no weight is positive (see the module docs).
    pub fn lookup(&self, p: Vec3, n: Vec3, channels: &[(usize, usize)], out: &mut [f32]) -> bool {
        out.fill(0.0);
        let Some(want) = NonZero::new(NEAREST.min(self.points.len())) else {
            return false;
        };
        if !p.is_finite() {
            return false;
        }
        let found = self.tree.nearest_n::<SquaredEuclidean>(&p.to_array(), want);
        let n = n.normalize_or_zero();
        let mut weights = [0.0f32; NEAREST];
        let mut total = 0.0;
        for (w, f) in weights.iter_mut().zip(&found) {
            let point = self.cloud.point(self.points[f.item as usize] as usize);
            let normal = Vec3::new(point[3], point[4], point[5]).normalize_or_zero();
            let r2 = point[6] * point[6];
            let along = n.dot(normal).max(0.0);
            let near = if r2 > 0.0 {
                (-INVERSE_WIDTH_SQUARED * f.distance / r2).exp()
            } else if f.distance == 0.0 {
                1.0
            } else {
                0.0
            };
            *w = along * near;
            if w.is_finite() {
                total += *w;
            } else {
                *w = 0.0;
            }
        }
        if !(total > 0.0) {
            return false;
        }
        for (w, f) in weights.iter().zip(&found) {
            let point = self.cloud.point(self.points[f.item as usize] as usize);
            let mut at = 0;
            for &(offset, width) in channels {
                for k in 0..width {
                    out[at + k] += w / total * point[offset + k];
                }
                at += width;
            }
        }
        true
    }
}

/// One `bake3d` call's points: its channels and [`stride_of`] floats per point.
#[derive(Debug)]
struct Batch {
    channels: Vec<Channel>,
    data: Vec<f32>,
}

/// One `bake()` call's value width and its samples (`2 + width` floats each).
type FlatCall = (usize, Vec<f32>);

/// A read cloud, or why it could not be had (the same answer on every lookup of the frame).
type CloudLoad = Result<Arc<CloudIndex>, String>;

/// A frame's point clouds: what its `bake3d` calls baked, per file, and the files its
/// `texture3d` calls read (each once). Clones share both. Not part of a frame's description sent
/// to workers: each process has its own.
#[derive(Clone, Default)]
pub struct PointClouds {
    baked: Arc<Mutex<BTreeMap<String, Vec<Batch>>>>,
    /// RSL `bake()`'s 2-D samples per file: each call's value width and its samples.
    flat: Arc<Mutex<BTreeMap<String, Vec<FlatCall>>>>,
    loaded: Arc<Mutex<Vec<(String, CloudLoad)>>>,
}

impl std::fmt::Debug for PointClouds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PointClouds")
    }
}

impl PartialEq for PointClouds {
    /// A cache of files and a sink of points: they do not tell two frames apart.
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl PointClouds {
    /// Adds one call's points (per point [`FIXED`] floats, then `channels`' values) to `file`.
    pub fn bake(&self, file: &str, channels: Vec<Channel>, data: Vec<f32>) {
        if data.is_empty() {
            return;
        }
        let mut baked = self
            .baked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        baked
            .entry(file.to_string())
            .or_default()
            .push(Batch { channels, data });
    }

    /// Adds one `bake()` call's samples (`s t` and `width` floats each) to the 2-D bake `file`
    /// ([`crate::texture::bake`]).
    pub fn bake_2d(&self, file: &str, width: usize, data: Vec<f32>) {
        if data.is_empty() {
            return;
        }
        let mut flat = self.flat.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        flat.entry(file.to_string()).or_default().push((width, data));
    }

    /// True when some call has baked a point (or a 2-D sample) this frame.
    pub fn is_baking(&self) -> bool {
        !self.baked.lock().unwrap_or_else(std::sync::PoisonError::into_inner).is_empty() || !self.flat.lock().unwrap_or_else(std::sync::PoisonError::into_inner).is_empty()
    }

    /// Takes the 2-D bakes: each file's samples sorted and without exact repeats, with warnings
    /// about values baked at two widths (the narrowest kept, the others left out).
    pub fn take_baked_2d(&self) -> Vec<(String, crate::texture::bake::Bake2d, Vec<String>)> {
        let flat = std::mem::take(&mut *self.flat.lock().unwrap_or_else(std::sync::PoisonError::into_inner));
        flat.into_iter()
            .map(|(name, calls)| {
                let width = calls.iter().map(|(w, _)| *w).min().unwrap_or(1);
                let mut warnings = Vec::new();
                if let Some((other, _)) = calls.iter().find(|(w, _)| *w != width) {
                    warnings.push(format!("bake(\"{name}\"): values were baked {width} and {other} floats wide: only the {width}-float ones are kept"));
                }
                let rows: Vec<f32> = calls.iter().filter(|(w, _)| *w == width).flat_map(|(_, d)| d.iter().copied()).collect();
                let data = sorted_unique(&rows, 2 + width);
                (name, crate::texture::bake::Bake2d { width, data }, warnings)
            })
            .collect()
    }

    /// Takes what was baked: each file's name and its points merged, sorted and without exact
    /// duplicates (see the module docs), with warnings about channels baked at two widths.
    pub fn take_baked(&self) -> Vec<(String, PointCloud, Vec<String>)> {
        let baked = std::mem::take(
            &mut *self
                .baked
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        );
        baked
            .into_iter()
            .map(|(name, batches)| {
                let (cloud, warnings) = merge(&name, batches);
                (name, cloud, warnings)
            })
            .collect()
    }

    /// Writes each baked file where `places` puts a file the scene writes. Returns what was
    /// written and located messages for what could not be.
    pub fn write_baked(&self, places: &dyn FilePlaces) -> (Vec<PathBuf>, Vec<String>) {
        let mut written = Vec::new();
        let mut messages = Vec::new();
        for (name, cloud, warnings) in self.take_baked() {
            messages.extend(warnings.into_iter().map(|w| format!("warning: {w}")));
            let path = places.written(Path::new(&name));
            match cloud.write(&path) {
                Ok(()) => {
                    tracing::info!(file = %path.display(), points = cloud.len(), "baked point cloud");
                    written.push(path);
                }
                Err(e) => messages.push(format!("error: bake3d: {e}")),
            }
        }
        for (name, bake, warnings) in self.take_baked_2d() {
            messages.extend(warnings.into_iter().map(|w| format!("warning: {w}")));
            let path = places.written(Path::new(&name));
            match bake.write(&path) {
                Ok(()) => {
                    tracing::info!(file = %path.display(), samples = bake.data.len() / (2 + bake.width), "baked 2-D samples");
                    written.push(path);
                }
                Err(e) => messages.push(format!("error: bake: {e}")),
            }
        }
        (written, messages)
    }

    /// The cloud `name` (looked for as textures are), read on the first call for that name.
    pub fn get(
        &self,
        name: &str,
        textures: &crate::texture::Textures,
    ) -> Result<Arc<CloudIndex>, String> {
        let mut loaded = self
            .loaded
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((_, found)) = loaded.iter().find(|(n, _)| n == name) {
            return found.clone();
        }
        // Read under the lock: a frame names few clouds, and a second thread would read the same.
        let found = crate::texture::find_file(name, textures, "point cloud").and_then(|path| {
            let cloud = PointCloud::read(&path).map_err(|e| e.to_string())?;
            tracing::info!(file = %path.display(), points = cloud.len(), "point cloud");
            Ok(Arc::new(CloudIndex::new(cloud)))
        });
        loaded.push((name.to_string(), found.clone()));
        found
    }
}

/// One file's batches as one cloud: channels in name order (a name baked at two widths keeps
/// its narrowest, with a warning), points sorted by their floats' bits, exact repeats dropped.
fn merge(name: &str, batches: Vec<Batch>) -> (PointCloud, Vec<String>) {
    let all: BTreeSet<&Channel> = batches.iter().flat_map(|b| &b.channels).collect();
    let mut channels: Vec<Channel> = Vec::new();
    let mut warnings = Vec::new();
    for c in all {
        match channels.last() {
            Some(last) if last.name == c.name => warnings.push(format!("bake3d(\"{name}\"): channel \"{}\" was baked {} and {} floats wide: the {}-float values are kept", c.name, last.width, c.width, last.width)),
            _ => channels.push(c.clone()),
        }
    }
    let layout = PointCloud {
        channels,
        data: Vec::new(),
    };
    let stride = layout.stride();
    let mut rows: Vec<f32> = Vec::new();
    for b in &batches {
        let from = stride_of(&b.channels);
        // Where each of the batch's channels goes in the merged layout (None: dropped).
        let mut moves = Vec::new();
        let mut offset = FIXED;
        for c in &b.channels {
            let to = layout
                .channel(&c.name)
                .filter(|&(_, w)| w == c.width as usize)
                .map(|(o, _)| o);
            moves.push((offset, to, c.width as usize));
            offset += c.width as usize;
        }
        for point in b.data.chunks_exact(from) {
            let start = rows.len();
            rows.resize(start + stride, 0.0);
            let row = &mut rows[start..];
            row[..FIXED].copy_from_slice(&point[..FIXED]);
            for &(at, to, width) in &moves {
                if let Some(to) = to {
                    row[to..to + width].copy_from_slice(&point[at..at + width]);
                }
            }
        }
    }
    (PointCloud { channels: layout.channels, data: sorted_unique(&rows, stride) }, warnings)
}

/// `rows` (`stride` floats each) sorted by their floats' bits, exact repeats dropped: the same
/// rows in any order give the same result.
fn sorted_unique(rows: &[f32], stride: usize) -> Vec<f32> {
    let count = rows.len() / stride;
    let key = |i: usize| &rows[i * stride..(i + 1) * stride];
    let bits = |i: usize| key(i).iter().map(|v| v.to_bits());
    let mut order: Vec<usize> = (0..count).collect();
    order.sort_unstable_by(|&a, &b| bits(a).cmp(bits(b)));
    order.dedup_by(|a, b| bits(*a).eq(bits(*b)));
    let mut data = Vec::with_capacity(order.len() * stride);
    for i in order {
        data.extend_from_slice(key(i));
    }
    data
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
