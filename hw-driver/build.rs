//! Build script of hw-driver: make the binaries of this package (unit and integration tests,
//! examples, bins) find `libmujoco.so` at run time without LD_LIBRARY_PATH, by adding an rpath
//! to the folder that mujoco-rs links against (`MUJOCO_DYNAMIC_LINK_DIR`, default
//! `<workspace>/target/mujoco/lib`, made by scripts/setup-mujoco.sh).
//!
//! `cargo::rustc-link-arg` only reaches this package's own link targets: a binary of another
//! package that depends on hw-driver needs the same line in its own build script.

use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let dir = match env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let manifest = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
            manifest.join("..").join("target").join("mujoco").join("lib")
        }
    };
    if !dir.join("libmujoco.so").exists() {
        println!("cargo::warning=hw-driver: no libmujoco.so in {} (run scripts/setup-mujoco.sh)", dir.display());
    }
    let target_os = env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if target_os != "windows" {
        // ELF (Linux, BSD) and Mach-O linkers both take -rpath.
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
    }
}
