//! Build script of the `amber` package: an rpath to MuJoCo's folder, so that the `amber` binary
//! (which links hw-driver's MuJoCo backend) finds libmujoco.so at run time without
//! LD_LIBRARY_PATH. hw-driver's own build script does the same for its test binaries;
//! `cargo::rustc-link-arg` does not reach the binaries of dependent packages.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
