//! Compiles `proto/reyes/v1/reyes.proto` with protox (pure Rust), so no protoc is needed, and
//! writes the file descriptor set for gRPC reflection. Also derives the build id: a hash of the
//! sources that define what travels between master and workers (the protocol, the core's payload
//! types and rendering, the scheduler), so two builds of the same crate version with different
//! code refuse each other.
use std::hash::Hasher;
use std::path::Path;

/// The source trees the build id covers, relative to this crate.
const COVERED: &[&str] = &["proto", "src", "../core/src", "../sched/src"];

/// Every file under `dir`, sorted (so the hash does not depend on the directory order).
fn files_under(dir: &Path, out: &mut Vec<std::path::PathBuf>) -> std::io::Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let path = e.path();
        if e.file_type()?.is_dir() {
            files_under(&path, out)?;
        } else {
            out.push(path);
        }
    }
    Ok(())
}

fn source_hash() -> Result<u64, Box<dyn std::error::Error>> {
    let mut h = fnv::FnvHasher::default();
    for dir in COVERED {
        println!("cargo:rerun-if-changed={dir}");
        let mut files = Vec::new();
        files_under(Path::new(dir), &mut files)?;
        for f in files {
            // The path relative to the crate, then the contents: a moved file changes the id.
            h.write(f.to_string_lossy().replace('\\', "/").as_bytes());
            h.write(&std::fs::read(&f)?);
        }
    }
    Ok(h.finish())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rustc-env=REYES_SOURCE_HASH={:016x}", source_hash()?);
    let proto = "proto/reyes/v1/reyes.proto";
    println!("cargo:rerun-if-changed={proto}");
    let fds = protox::compile([proto], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("reyes_descriptor.bin"), prost::Message::encode_to_vec(&fds))?;
    // Payload fields become `bytes::Bytes`, so routing work items and pixels never copies them.
    // The codec reserves each message's length before encoding it (src/codec.rs).
    tonic_prost_build::configure().bytes(".reyes.v1").codec_path("crate::codec::ReservingCodec").compile_fds(fds)?;
    Ok(())
}
