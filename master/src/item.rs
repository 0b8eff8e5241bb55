//! A work item as the master holds it in a bucket's inbox: its encoded bytes, sent to workers
//! as they are (the master never decodes them for routing), and the raster rows whose pixels it
//! can change ([`reyes_core::render::reach_rows`]), so that a band of a shared bucket is sent
//! only the items that can change its rows.

use bytes::Bytes;

/// An encoded work item and the rows it can reach.
#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    /// The postcard-encoded `reyes_core::render::WorkItem`.
    pub bytes: Bytes,
    /// The raster rows `(top, bottom)` it can change pixels of; `None`: any row.
    pub reach: Option<(f32, f32)>,
}

impl Item {
    /// True when a band of rows `[first, end)` needs this item.
    pub fn reaches_band(&self, band: (u32, u32)) -> bool {
        reyes_core::render::reaches_band(self.reach, band)
    }
}

impl From<Bytes> for Item {
    /// An item that may reach any row.
    fn from(bytes: Bytes) -> Self {
        Item { bytes, reach: None }
    }
}
