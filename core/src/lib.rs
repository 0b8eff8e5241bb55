//! reyes-core: the REYES renderer as a library, with no async runtime and no network.
//!
//! Data flow (the seed's scheme): [`rib`] parses a scene into RI calls; [`scene`] turns them into
//! frames of camera-space [`geom::Prim`]s; [`render`] files each primitive in the bucket holding
//! the top-left corner of its filter-grown raster bound, and processes ready buckets: split, dice
//! ([`grid`]), shade ([`shade`]), project and cull ([`shaded`]), sample and filter ([`hider`],
//! [`filter`]), forwarding what spills right or down to later buckets through a
//! [`render::BucketSink`]. [`output`] writes the images.

#![forbid(unsafe_code)]

pub mod aov;
pub mod attrs;
pub mod camera;
pub mod csg;
pub mod filter;
pub mod geom;
pub mod grid;
pub mod hider;
pub mod image_read;
pub mod lens;
pub mod math;
pub mod metrics;
pub mod motion;
pub mod occlusion;
pub mod output;
pub mod pointcloud;
pub mod render;
pub mod rib;
pub mod scene;
pub mod shade;
pub mod shaded;
pub mod shading;
pub mod shadow;
pub mod staged;
pub mod texture;
