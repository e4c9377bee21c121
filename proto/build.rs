//! Generates the `bootfly.v1` messages and services into `OUT_DIR`, plus the file descriptor set that
//! server reflection serves. protoc comes from `protoc-bin-vendored`, so no system protoc is needed;
//! the code is regenerated whenever a `.proto` file changes, so it cannot go stale.

use std::path::PathBuf;

const PROTOS: &[&str] = &[
    "proto/bootfly/v1/common.proto",
    "proto/bootfly/v1/transitions.proto",
    "proto/bootfly/v1/policy.proto",
    "proto/bootfly/v1/actors.proto",
    "proto/bootfly/v1/status.proto",
    "proto/bootfly/v1/learner.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    // SAFETY: build scripts are single-threaded; nothing else reads the environment concurrently.
    unsafe { std::env::set_var("PROTOC", protoc) };
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    println!("cargo:rerun-if-changed=proto");
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("bootfly_v1_descriptor.bin"))
        .compile_protos(PROTOS, &["proto"])?;
    Ok(())
}
