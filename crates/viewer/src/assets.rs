//! The page and everything it loads, embedded in the binary so the viewer
//! works with no internet.

pub struct Asset {
    pub content_type: &'static str,
    pub body: &'static [u8],
}

const JS: &str = "text/javascript; charset=utf-8";

/// The asset served at `path`, if any.
pub fn find(path: &str) -> Option<Asset> {
    let (content_type, body): (&str, &[u8]) = match path {
        "/" | "/index.html" => (
            "text/html; charset=utf-8",
            include_bytes!("../assets/index.html"),
        ),
        "/viewer.js" => (JS, include_bytes!("../assets/viewer.js")),
        "/viewer.css" => (
            "text/css; charset=utf-8",
            include_bytes!("../assets/viewer.css"),
        ),
        "/vendor/three.module.min.js" => {
            (JS, include_bytes!("../assets/vendor/three.module.min.js"))
        }
        "/vendor/OrbitControls.js" => (JS, include_bytes!("../assets/vendor/OrbitControls.js")),
        "/vendor/LICENSE-three.txt" => (
            "text/plain; charset=utf-8",
            include_bytes!("../assets/vendor/LICENSE-three.txt"),
        ),
        _ => return None,
    };
    Some(Asset { content_type, body })
}
