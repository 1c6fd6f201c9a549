//! Builds the Kinect v2 shim (`kinect2-shim/shim.cpp`) against the
//! libfreenect2 pkg-config finds, only with the `kinect2` feature: the
//! default build needs no C++ compiler flags, no libfreenect2 and no
//! pkg-config. docs/FIELD-PC.md says how to build and install libfreenect2.

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    #[cfg(feature = "kinect2")]
    kinect2::build();
}

#[cfg(feature = "kinect2")]
mod kinect2 {
    pub fn build() {
        println!("cargo::rerun-if-changed=kinect2-shim/shim.cpp");
        println!("cargo::rerun-if-changed=kinect2-shim/shim.h");
        println!("cargo::rerun-if-changed=kinect2-shim/cpu_depth.cpp");
        println!("cargo::rerun-if-changed=kinect2-shim/colour_timing.cpp");
        println!("cargo::rerun-if-env-changed=PKG_CONFIG_PATH");
        println!("cargo::rerun-if-env-changed=LIBFREENECT2_SRC");
        let library = match pkg_config::Config::new()
            .atleast_version("0.2")
            .probe("freenect2")
        {
            Ok(library) => library,
            Err(e) => {
                // A build script's panic shows a backtrace hint and the
                // message buried; this is the one line that matters.
                eprintln!(
                    "error: the `kinect2` feature needs libfreenect2 ≥ 0.2, found by pkg-config as \
                     `freenect2`, and it was not found. Build and install it (docs/FIELD-PC.md, \
                     \"Building libfreenect2\"), or point PKG_CONFIG_PATH at its lib/pkgconfig \
                     folder.\npkg-config said: {e}"
                );
                std::process::exit(1);
            }
        };
        let mut build = cc::Build::new();
        build
            .cpp(true)
            .std("c++14")
            .file("kinect2-shim/shim.cpp")
            .file("kinect2-shim/cpu_depth.cpp")
            .file("kinect2-shim/colour_timing.cpp")
            .warnings(true)
            .extra_warnings(true);
        // libfreenect2's CPU depth processor, for `pcs bench
        // --kinect2-decode`, is declared only in the internal headers of
        // its source tree: built in when that tree is given.
        if let Some(src) = std::env::var_os("LIBFREENECT2_SRC") {
            build
                .include(std::path::Path::new(&src).join("include/internal"))
                .define("PCS_K2_INTERNAL_HEADERS", None);
            // The bench also calls TurboJPEG (libfreenect2's colour
            // library) directly, for its scaled decodes.
            match pkg_config::probe_library("libturbojpeg") {
                Ok(turbo) => {
                    for path in &turbo.include_paths {
                        build.include(path);
                    }
                }
                Err(e) => {
                    eprintln!(
                        "error: with LIBFREENECT2_SRC set, the `kinect2` feature also needs \
                         TurboJPEG's headers and pkg-config file (`libturbojpeg0-dev` on \
                         Debian), as libfreenect2's colour processor does, and they were not \
                         found.\npkg-config said: {e}"
                    );
                    std::process::exit(1);
                }
            }
        }
        for path in &library.include_paths {
            build.include(path);
        }
        build.compile("pcs_kinect2_shim");
    }
}
