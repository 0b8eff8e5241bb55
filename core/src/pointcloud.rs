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
//! - **Gathered elsewhere.** A farm worker bakes each bucket into a [`PointClouds`] of its own,
//!   takes its batches unmerged ([`PointClouds::take_batches`], a [`Baked`], cut into bounded
//!   pieces by [`Baked::split`]) and sends them to the master, which adds the batches of the
//!   buckets it accepts ([`PointClouds::add_batches`], checked by [`Baked::check`]) and merges
//!   them at the frame's end as `reyes render` does: the merge does not depend on how the points
//!   were cut into batches or in which order they came.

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
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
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
        let bad = |message: String| PointCloudError::Read { path: path.to_path_buf(), message };
        let mut r = Reader { bytes, at: 0 };
        if r.take(MAGIC.len()).ok_or_else(|| bad("too short to be a point cloud".into()))? != MAGIC {
            return Err(bad("not a point cloud of ours (bad magic)".into()));
        }
        let truncated = || bad("truncated header".into());
        let version = r.u32().ok_or_else(truncated)?;
        if version != VERSION {
            return Err(bad(format!("format version {version}; this renderer reads {VERSION}")));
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
            let name = std::str::from_utf8(r.take(len as usize).ok_or_else(truncated)?).map_err(|_| bad("a channel name is not UTF-8".into()))?.to_string();
            let width = r.u32().ok_or_else(truncated)?;
            if width == 0 || width > MAX_WIDTH {
                return Err(bad(format!("channel \"{name}\" is {width} floats wide (1 to {MAX_WIDTH})")));
            }
            channels.push(Channel { name, width });
        }
        let points = r.u64().ok_or_else(truncated)?;
        let floats = (points as u128) * stride_of(&channels) as u128;
        let rest = (bytes.len() - r.at) as u128;
        if floats * 4 != rest {
            return Err(bad(format!("{points} points need {} bytes of data, the file has {rest}", floats * 4)));
        }
        let data = bytes[r.at..].chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        Ok(PointCloud { channels, data })
    }

    /// Reads a file.
    pub fn read(path: &Path) -> Result<PointCloud, PointCloudError> {
        let bytes = std::fs::read(path).map_err(|e| PointCloudError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        PointCloud::from_bytes(&bytes, path)
    }

    /// Writes a file atomically (beside its name, then renamed).
    pub fn write(&self, path: &Path) -> Result<(), PointCloudError> {
        let err = |e: std::io::Error| PointCloudError::Write { path: path.to_path_buf(), message: e.to_string() };
        let bytes = self.to_bytes();
        crate::staged::write_then_rename(path, |partial| std::fs::write(partial, &bytes).map_err(err), err)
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
        self.take(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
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
        f.debug_struct("CloudIndex").field("channels", &self.cloud.channels).field("points", &self.points.len()).finish()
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
        CloudIndex { cloud, tree, points }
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

/// One `bake3d` call's points, unmerged: the cloud's file name as the shader gave it, the call's
/// channels and [`FIXED`] plus their widths' floats per point.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BakedCloud {
    /// The file name the shader gave.
    pub file: String,
    /// The call's channels, in its order.
    pub channels: Vec<Channel>,
    /// The points' floats.
    pub data: Vec<f32>,
}

/// One `bake()` call's 2-D samples, unmerged: the file name, the value's width and `2 + width`
/// floats per sample.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BakedFlat {
    /// The file name the shader gave.
    pub file: String,
    /// Floats per value.
    pub width: u32,
    /// The samples' floats.
    pub data: Vec<f32>,
}

/// What part of a frame baked (a farm bucket), as its calls' batches, not merged: what a worker
/// sends the master ([`PointClouds::take_batches`], [`PointClouds::add_batches`]).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Baked {
    /// `bake3d` batches.
    pub clouds: Vec<BakedCloud>,
    /// `bake()` batches.
    pub flat: Vec<BakedFlat>,
}

/// Why batches received from elsewhere cannot be added ([`Baked::check`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BakedError {
    /// A batch names no file.
    #[error("a baked batch names no file")]
    NoFile,
    /// A channel's width or the number of channels is out of range.
    #[error("bake3d(\"{file}\"): {why}")]
    BadChannels {
        /// The file.
        file: String,
        /// What is wrong.
        why: String,
    },
    /// The floats are not a whole number of points (samples).
    #[error("{call}(\"{file}\"): {floats} floats are not a whole number of {stride}-float points")]
    Ragged {
        /// `bake3d` or `bake`.
        call: &'static str,
        /// The file.
        file: String,
        /// Floats held.
        floats: usize,
        /// Floats per point.
        stride: usize,
    },
}

impl Baked {
    /// True when nothing was baked.
    pub fn is_empty(&self) -> bool {
        self.clouds.is_empty() && self.flat.is_empty()
    }

    /// Floats held (points and samples), to bound the pieces sent.
    pub fn floats(&self) -> usize {
        self.clouds.iter().map(|c| c.data.len()).sum::<usize>() + self.flat.iter().map(|f| f.data.len()).sum::<usize>()
    }

    /// The file names baked into, each once, in order.
    pub fn files(&self) -> BTreeSet<&str> {
        self.clouds.iter().map(|c| c.file.as_str()).chain(self.flat.iter().map(|f| f.file.as_str())).collect()
    }

    /// Checks batches received from elsewhere: each names a file, has at most `MAX_CHANNELS`
    /// channels of 1 to [`MAX_WIDTH`] floats (a 2-D value 1 to
    /// [`crate::texture::bake::MAX_WIDTH`]) and whole points.
    pub fn check(&self) -> Result<(), BakedError> {
        for c in &self.clouds {
            if c.file.is_empty() {
                return Err(BakedError::NoFile);
            }
            if c.channels.len() > MAX_CHANNELS as usize {
                return Err(BakedError::BadChannels { file: c.file.clone(), why: format!("{} channels, more than {MAX_CHANNELS}", c.channels.len()) });
            }
            if let Some(bad) = c.channels.iter().find(|ch| ch.width == 0 || ch.width > MAX_WIDTH) {
                return Err(BakedError::BadChannels { file: c.file.clone(), why: format!("channel \"{}\" is {} floats wide, not 1 to {MAX_WIDTH}", bad.name, bad.width) });
            }
            let stride = stride_of(&c.channels);
            if c.data.len() % stride != 0 {
                return Err(BakedError::Ragged { call: "bake3d", file: c.file.clone(), floats: c.data.len(), stride });
            }
        }
        for f in &self.flat {
            if f.file.is_empty() {
                return Err(BakedError::NoFile);
            }
            let stride = 2 + f.width as usize;
            if f.width == 0 || f.width as usize > crate::texture::bake::MAX_WIDTH || f.data.len() % stride != 0 {
                return Err(BakedError::Ragged { call: "bake", file: f.file.clone(), floats: f.data.len(), stride });
            }
        }
        Ok(())
    }

    /// The batches cut into pieces of at most about `max_floats` floats each (a batch longer than
    /// that is cut between its points), in order; none when nothing was baked. Adding the pieces
    /// in any order merges to the same files as adding `self`.
    pub fn split(self, max_floats: usize) -> Vec<Baked> {
        let max = max_floats.max(1);
        let mut pieces = Vec::new();
        let mut piece = Baked::default();
        let mut held = 0usize;
        let room = |piece: &mut Baked, held: &mut usize, pieces: &mut Vec<Baked>, adding: usize| {
            if *held > 0 && *held + adding > max {
                pieces.push(std::mem::take(piece));
                *held = 0;
            }
            *held += adding;
        };
        for c in self.clouds {
            let stride = stride_of(&c.channels);
            let per = (max / stride).max(1) * stride;
            for rows in c.data.chunks(per) {
                room(&mut piece, &mut held, &mut pieces, rows.len());
                piece.clouds.push(BakedCloud { file: c.file.clone(), channels: c.channels.clone(), data: rows.to_vec() });
            }
        }
        for f in self.flat {
            let stride = 2 + f.width as usize;
            let per = (max / stride).max(1) * stride;
            for rows in f.data.chunks(per) {
                room(&mut piece, &mut held, &mut pieces, rows.len());
                piece.flat.push(BakedFlat { file: f.file.clone(), width: f.width, data: rows.to_vec() });
            }
        }
        if !piece.is_empty() {
            pieces.push(piece);
        }
        pieces
    }
}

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
        let mut baked = self.baked.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        baked.entry(file.to_string()).or_default().push(Batch { channels, data });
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

    /// Takes what was baked so far as its calls' batches, unmerged (a farm worker's bucket; see
    /// the module docs).
    pub fn take_batches(&self) -> Baked {
        let baked = std::mem::take(&mut *self.baked.lock().unwrap_or_else(std::sync::PoisonError::into_inner));
        let flat = std::mem::take(&mut *self.flat.lock().unwrap_or_else(std::sync::PoisonError::into_inner));
        Baked {
            clouds: baked.into_iter().flat_map(|(file, batches)| batches.into_iter().map(move |b| BakedCloud { file: file.clone(), channels: b.channels, data: b.data })).collect(),
            flat: flat.into_iter().flat_map(|(file, calls)| calls.into_iter().map(move |(width, data)| BakedFlat { file: file.clone(), width: width as u32, data })).collect(),
        }
    }

    /// Adds batches baked elsewhere ([`Self::take_batches`] of a farm worker's bucket), as if
    /// this frame's calls had baked them. Refuses, adding nothing, batches that do not pass
    /// [`Baked::check`].
    pub fn add_batches(&self, baked: Baked) -> Result<(), BakedError> {
        baked.check()?;
        for c in baked.clouds {
            self.bake(&c.file, c.channels, c.data);
        }
        for f in baked.flat {
            self.bake_2d(&f.file, f.width as usize, f.data);
        }
        Ok(())
    }

    /// The files baked into so far (clouds and 2-D bakes), each once, in name order.
    pub fn baked_files(&self) -> Vec<String> {
        let baked = self.baked.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let flat = self.flat.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        baked.keys().chain(flat.keys()).cloned().collect::<BTreeSet<_>>().into_iter().collect()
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
        let baked = std::mem::take(&mut *self.baked.lock().unwrap_or_else(std::sync::PoisonError::into_inner));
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
    pub fn get(&self, name: &str, textures: &crate::texture::Textures) -> Result<Arc<CloudIndex>, String> {
        let mut loaded = self.loaded.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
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
            Some(last) if last.name == c.name => {
                warnings.push(format!("bake3d(\"{name}\"): channel \"{}\" was baked {} and {} floats wide: the {}-float values are kept", c.name, last.width, c.width, last.width))
            }
            _ => channels.push(c.clone()),
        }
    }
    let layout = PointCloud { channels, data: Vec::new() };
    let stride = layout.stride();
    let mut rows: Vec<f32> = Vec::new();
    for b in &batches {
        let from = stride_of(&b.channels);
        // Where each of the batch's channels goes in the merged layout (None: dropped).
        let mut moves = Vec::new();
        let mut offset = FIXED;
        for c in &b.channels {
            let to = layout.channel(&c.name).filter(|&(_, w)| w == c.width as usize).map(|(o, _)| o);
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
    if stride == 0 {
        return Vec::new();
    }
    let count = rows.len() / stride;
    let bits: Vec<u32> = rows[..count * stride].iter().map(|v| v.to_bits()).collect();
    let row = |i: usize| &bits[i * stride..(i + 1) * stride];
    // Lexicographic on the bits, with the first two floats (a point's x and y, which rarely
    // tie) packed into one key, so that most comparisons are one integer's.
    let lead = |i: usize| {
        let r = row(i);
        (u64::from(r[0]) << 32) | u64::from(r.get(1).copied().unwrap_or(0))
    };
    let mut order: Vec<(u64, usize)> = (0..count).map(|i| (lead(i), i)).collect();
    order.sort_unstable_by(|a, b| a.0.cmp(&b.0).then_with(|| row(a.1).cmp(row(b.1))));
    order.dedup_by(|a, b| a.0 == b.0 && row(a.1) == row(b.1));
    let mut data = Vec::with_capacity(order.len() * stride);
    for (_, i) in order {
        data.extend_from_slice(&rows[i * stride..(i + 1) * stride]);
    }
    data
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
