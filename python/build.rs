//! Build script of the extension: where it finds libmujoco.so at run time (hw-driver's MuJoCo
//! backend links it; `cargo::rustc-link-arg` of hw-driver does not reach this cdylib). First the
//! `mujoco` wheel installed beside the package (`$ORIGIN/../mujoco`, the package's dependency
//! mujoco==3.17.0), then the folder the build linked against (`MUJOCO_DYNAMIC_LINK_DIR`).

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default() == "windows" {
        return;
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
