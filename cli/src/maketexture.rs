//! `reyes maketexture IN OUT`: makes a mipmapped, tiled texture file ahead of time (as txmake
//! or teqser do), the same file `MakeTexture` writes; with `--bake N`, from a 2-D bake file.

use anyhow::{Context, Result};
use clap::Args;
use reyes_core::texture::Wrap;
use reyes_core::texture::make::{MakeKind, MipFilter, make_baked_texture, make_texture_file};
use std::path::PathBuf;
use std::process::ExitCode;

/// What kind of map to make.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MapArg {
    /// A texture looked up by (s, t).
    Texture,
    /// A lat-long environment map.
    Latlong,
    /// A cube-face environment (six inputs: +x −x +y −y +z −z).
    Cube,
}

/// Arguments of `reyes maketexture`.
#[derive(Args, Debug, Clone)]
pub struct MakeTextureArgs {
    /// Input images (TIFF, PNG or EXR) and, last, the texture file to write. A cube takes six
    /// inputs.
    #[arg(required = true, num_args = 2..=7)]
    pub files: Vec<PathBuf>,
    /// Wrap mode along s and t (`periodic`, `clamp`, `black`), or `S,T`.
    #[arg(long, default_value = "periodic")]
    pub wrap: String,
    /// Filter of the coarser levels: `box` or `gaussian`.
    #[arg(long, default_value = "box", value_parser = ["box", "gaussian", "triangle", "catmull-rom", "sinc"])]
    pub filter: String,
    /// Filter width in coarse texels (1 or more), or `S,T`.
    #[arg(long, default_value = "1")]
    pub width: String,
    /// What to make.
    #[arg(long, value_enum, default_value = "texture")]
    pub map: MapArg,
    /// A cube's faces' field of view in degrees.
    #[arg(long, default_value_t = 90.0)]
    pub fov: f32,
    /// The input is a 2-D bake file (RSL `bake()`'s samples): make an N×N texture of it, as
    /// teqser's `-bake=N` does.
    #[arg(long, value_name = "N")]
    pub bake: Option<u32>,
}

fn pair<T: Copy>(text: &str, parse: impl Fn(&str) -> Option<T>, what: &str) -> Result<(T, T)> {
    let parts: Vec<&str> = text.split(',').collect();
    let value = |p: &str| parse(p.trim()).with_context(|| format!("{what}: cannot read \"{p}\""));
    match parts.as_slice() {
        [one] => {
            let v = value(one)?;
            Ok((v, v))
        }
        [s, t] => Ok((value(s)?, value(t)?)),
        _ => anyhow::bail!("{what}: give one value or two (S,T)"),
    }
}

/// Runs `reyes maketexture`.
pub fn run(args: MakeTextureArgs) -> Result<ExitCode> {
    let (swrap, twrap) = pair(&args.wrap, Wrap::from_name, "--wrap")?;
    let (sw, tw) = pair(&args.width, |p| p.parse::<f32>().ok().filter(|v| v.is_finite() && *v > 0.0), "--width")?;
    let Some((output, inputs)) = args.files.split_last() else { anyhow::bail!("give inputs and an output") };
    if let Some(size) = args.bake {
        let [input] = inputs else { anyhow::bail!("--bake takes one bake file and the texture to write") };
        if args.map != MapArg::Texture {
            anyhow::bail!("--bake makes a texture, not an environment");
        }
        make_baked_texture(input, size, output, swrap, twrap, &MipFilter::from_request(&args.filter, sw, tw))?;
        tracing::info!(output = %output.display(), size, "baked texture made");
        return Ok(ExitCode::SUCCESS);
    }
    let kind = match args.map {
        MapArg::Texture => MakeKind::Texture { swrap, twrap },
        MapArg::Latlong => MakeKind::LatLong,
        MapArg::Cube => MakeKind::CubeFace { fov: args.fov },
    };
    make_texture_file(inputs, output, &kind, &MipFilter::from_request(&args.filter, sw, tw))?;
    tracing::info!(output = %output.display(), "texture made");
    Ok(ExitCode::SUCCESS)
}
