//! The font the bitmap (PNG) plots and contact sheet draw their text with: a Latin subset of
//! DejaVu Sans (`cli/assets/`, Bitstream Vera licence), built into the binary and registered with
//! plotters as `sans-serif` once.

use anyhow::{Result, anyhow};
use std::sync::OnceLock;

/// The family name the plots ask for.
pub const FAMILY: &str = "sans-serif";

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans-subset.ttf");

/// Registers the font (idempotent; every call after the first returns the first's outcome).
pub fn register() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| plotters::style::register_font(FAMILY, plotters::style::FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(anyhow!("the built-in plot font does not parse")) }
}
