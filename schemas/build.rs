//! Compiles `proto/` with protox (no system `protoc`) into Rust types and a binary
//! FileDescriptorSet that MCAP schema records carry.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "proto/foxglove/RawImage.proto",
        "proto/foxglove/CompressedImage.proto",
        "proto/foxglove/CameraCalibration.proto",
        "proto/foxglove/FrameTransform.proto",
        "proto/foxglove/PoseInFrame.proto",
        "proto/softspin/trial.proto",
        "proto/softspin/sim.proto",
    ];
    println!("cargo:rerun-if-changed=proto");
    let fds = protox::compile(files, ["proto"])?;
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let bytes = prost::Message::encode_to_vec(&fds);
    std::fs::write(out_dir.join("descriptor_set.bin"), bytes)?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
