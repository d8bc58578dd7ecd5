//! Compiles the dm_env_rpc protocol (proto/, the protocol's own files) into the server's
//! message and service types. protox parses the .proto files in Rust, so no system `protoc`
//! is needed; the well-known types (google/protobuf/any.proto) come with it.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo::rerun-if-changed=proto");
    if std::env::var_os("CARGO_FEATURE_SERVE").is_none() {
        return Ok(());
    }
    let fds = protox::compile(
        [
            "dm_env_rpc/v1/dm_env_rpc.proto",
            "dm_env_rpc/v1/extensions/properties.proto",
        ],
        ["proto"],
    )?;
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(fds)?;
    Ok(())
}
