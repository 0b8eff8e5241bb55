//! Compiles `proto/reyes/v1/reyes.proto` with protox (pure Rust), so no protoc is needed, and
//! writes the file descriptor set for gRPC reflection.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "proto/reyes/v1/reyes.proto";
    println!("cargo:rerun-if-changed={proto}");
    let fds = protox::compile([proto], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("reyes_descriptor.bin"), prost::Message::encode_to_vec(&fds))?;
    // Payload fields become `bytes::Bytes`, so routing work items and pixels never copies them.
    tonic_prost_build::configure().bytes(".reyes.v1").compile_fds(fds)?;
    Ok(())
}
