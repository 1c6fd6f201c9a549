//! Foxglove's message schemas as pcs writes them: JSON messages with a JSON
//! Schema (`jsonschema` encoding), one source for the MCAP writer
//! ([`crate::mcap`]) and the live Foxglove WebSocket server (`pcs-viewer`).
//!
//! The schema texts are written from the fields Foxglove documents for
//! `foxglove.PointCloud`, `RawImage`, `CameraCalibration`, `FrameTransform`
//! and `SceneUpdate`, with the fields pcs fills. Bytes are base64 strings
//! (`contentEncoding: base64`), as Foxglove reads them in JSON.
//!
//! Not for: protobuf or flatbuffer encodings, reading these messages
//! (only images and calibrations are read back, in [`crate::mcap`]).

use base64::Engine as _;
use serde::Serialize;

pub const POINT_CLOUD: &str = "foxglove.PointCloud";
pub const RAW_IMAGE: &str = "foxglove.RawImage";
pub const CAMERA_CALIBRATION: &str = "foxglove.CameraCalibration";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// Bytes per point of the clouds written: x, y, z `f32` metres, then red,
/// green, blue, alpha `u8`.
pub const POINT_STRIDE: usize = 16;

const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;
const VECTOR3: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
const QUATERNION: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;
const COLOR: &str = r#"{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"#;

/// The JSON Schema text of one of the schemas pcs writes.
pub fn schema_text(name: &str) -> Option<String> {
    let bytes = r#"{"type":"string","contentEncoding":"base64"}"#;
    let numbers = |n: usize| {
        format!(r#"{{"type":"array","items":{{"type":"number"}},"minItems":{n},"maxItems":{n}}}"#)
    };
    let pose = format!(
        r#"{{"type":"object","properties":{{"position":{VECTOR3},"orientation":{QUATERNION}}}}}"#
    );
    let props = match name {
        POINT_CLOUD => format!(
            r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{pose},"point_stride":{{"type":"integer","minimum":0}},"fields":{{"type":"array","items":{{"type":"object","properties":{{"name":{{"type":"string"}},"offset":{{"type":"integer","minimum":0}},"type":{{"type":"integer","description":"foxglove.NumericType: 1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 7 FLOAT32, 8 FLOAT64"}}}}}}}},"data":{bytes}"#
        ),
        RAW_IMAGE => format!(
            r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"width":{{"type":"integer","minimum":0}},"height":{{"type":"integer","minimum":0}},"encoding":{{"type":"string"}},"step":{{"type":"integer","minimum":0}},"data":{bytes}"#
        ),
        CAMERA_CALIBRATION => format!(
            r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"width":{{"type":"integer","minimum":0}},"height":{{"type":"integer","minimum":0}},"distortion_model":{{"type":"string"}},"D":{{"type":"array","items":{{"type":"number"}}}},"K":{},"R":{},"P":{}"#,
            numbers(9),
            numbers(9),
            numbers(12)
        ),
        FRAME_TRANSFORM => format!(
            r#""timestamp":{TIME},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{VECTOR3},"rotation":{QUATERNION}"#
        ),
        SCENE_UPDATE => {
            let point = VECTOR3;
            let list = |item: &str| format!(r#"{{"type":"array","items":{item}}}"#);
            let lines = list(&format!(
                r#"{{"type":"object","properties":{{"type":{{"type":"integer","description":"0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"}},"pose":{pose},"thickness":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"points":{},"color":{COLOR},"colors":{},"indices":{}}}}}"#,
                list(point),
                list(COLOR),
                list(r#"{"type":"integer"}"#)
            ));
            let sized = list(&format!(
                r#"{{"type":"object","properties":{{"pose":{pose},"size":{VECTOR3},"color":{COLOR}}}}}"#
            ));
            let cylinders = list(&format!(
                r#"{{"type":"object","properties":{{"pose":{pose},"size":{VECTOR3},"bottom_scale":{{"type":"number"}},"top_scale":{{"type":"number"}},"color":{COLOR}}}}}"#
            ));
            let arrows = list(&format!(
                r#"{{"type":"object","properties":{{"pose":{pose},"shaft_length":{{"type":"number"}},"shaft_diameter":{{"type":"number"}},"head_length":{{"type":"number"}},"head_diameter":{{"type":"number"}},"color":{COLOR}}}}}"#
            ));
            let texts = list(&format!(
                r#"{{"type":"object","properties":{{"pose":{pose},"billboard":{{"type":"boolean"}},"font_size":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"color":{COLOR},"text":{{"type":"string"}}}}}}"#
            ));
            let entity = format!(
                r#"{{"type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"arrows":{arrows},"cubes":{sized},"spheres":{sized},"cylinders":{cylinders},"lines":{lines},"texts":{texts}}}}}"#
            );
            let deletion = format!(
                r#"{{"type":"object","properties":{{"timestamp":{TIME},"type":{{"type":"integer","description":"0 MATCHING_ID, 1 ALL"}},"id":{{"type":"string"}}}}}}"#
            );
            format!(
                r#""deletions":{},"entities":{}"#,
                list(&deletion),
                list(&entity)
            )
        }
        _ => return None,
    };
    Some(format!(
        r#"{{"title":"{name}","type":"object","properties":{{{props}}}}}"#
    ))
}

/// A stamp as Foxglove's `{sec, nsec}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u64,
}

impl Time {
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: ns / 1_000_000_000,
            nsec: ns % 1_000_000_000,
        }
    }
}

fn time_json(ns: u64) -> String {
    let t = Time::from_ns(ns);
    format!(r#"{{"sec":{},"nsec":{}}}"#, t.sec, t.nsec)
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

/// Appends `head`, the base64 of `data` and the closing `"}`: the messages
/// whose last field is bytes, encoded without an intermediate value.
fn with_data(out: &mut String, head: &str, data: &[u8]) {
    out.clear();
    out.push_str(head);
    base64::engine::general_purpose::STANDARD.encode_string(data, out);
    out.push_str("\"}");
}

/// The packed bytes of a cloud: `points` are (x, y, z) metres and RGBA,
/// [`POINT_STRIDE`] bytes each; `data` is cleared first.
pub fn point_data(points: impl ExactSizeIterator<Item = ([f32; 3], [u8; 4])>, data: &mut Vec<u8>) {
    data.clear();
    data.reserve(points.len() * POINT_STRIDE);
    for ([x, y, z], rgba) in points {
        data.extend_from_slice(&x.to_le_bytes());
        data.extend_from_slice(&y.to_le_bytes());
        data.extend_from_slice(&z.to_le_bytes());
        data.extend_from_slice(&rgba);
    }
}

/// A `foxglove.PointCloud` of [`point_data`]'s bytes in `frame_id` (pose the
/// identity) into `out`.
pub fn point_cloud(out: &mut String, frame_id: &str, time_ns: u64, data: &[u8]) {
    let head = format!(
        r#"{{"timestamp":{},"frame_id":{},"pose":{{"position":{{"x":0,"y":0,"z":0}},"orientation":{{"x":0,"y":0,"z":0,"w":1}}}},"point_stride":{POINT_STRIDE},"fields":[{{"name":"x","offset":0,"type":7}},{{"name":"y","offset":4,"type":7}},{{"name":"z","offset":8,"type":7}},{{"name":"red","offset":12,"type":1}},{{"name":"green","offset":13,"type":1}},{{"name":"blue","offset":14,"type":1}},{{"name":"alpha","offset":15,"type":1}}],"data":""#,
        time_json(time_ns),
        json_string(frame_id)
    );
    with_data(out, &head, data);
}

/// An image's shape and pixel format.
#[derive(Clone, Copy, Debug)]
pub struct ImageLayout<'a> {
    pub width: u32,
    pub height: u32,
    /// e.g. `16UC1`, `rgb8`.
    pub encoding: &'a str,
    /// Bytes per row.
    pub step: u32,
}

/// A `foxglove.RawImage` into `out`.
pub fn raw_image(out: &mut String, frame_id: &str, time_ns: u64, layout: ImageLayout, data: &[u8]) {
    let ImageLayout {
        width,
        height,
        encoding,
        step,
    } = layout;
    let head = format!(
        r#"{{"timestamp":{},"frame_id":{},"width":{width},"height":{height},"encoding":{},"step":{step},"data":""#,
        time_json(time_ns),
        json_string(frame_id),
        json_string(encoding)
    );
    with_data(out, &head, data);
}

/// A `foxglove.CameraCalibration` of a pinhole camera without distortion.
pub fn camera_calibration(
    frame_id: &str,
    time_ns: u64,
    width: u32,
    height: u32,
    [fx, fy, cx, cy]: [f64; 4],
) -> String {
    serde_json::json!({
        "timestamp": Time::from_ns(time_ns),
        "frame_id": frame_id,
        "width": width,
        "height": height,
        "distortion_model": "plumb_bob",
        "D": [0.0, 0.0, 0.0, 0.0, 0.0],
        "K": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    })
    .to_string()
}

/// A `foxglove.FrameTransform`: `child` in `parent`, translation in metres,
/// rotation a unit quaternion (x, y, z, w).
pub fn frame_transform(
    time_ns: u64,
    parent: &str,
    child: &str,
    [tx, ty, tz]: [f64; 3],
    [qx, qy, qz, qw]: [f64; 4],
) -> String {
    serde_json::json!({
        "timestamp": Time::from_ns(time_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": tx, "y": ty, "z": tz},
        "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
    })
    .to_string()
}

/// Scene primitives (`foxglove.SceneUpdate`), the fields pcs fills; lengths
/// in metres, colours 0–1.
pub mod scene {
    use serde::Serialize;

    use super::Time;

    #[derive(Clone, Copy, Debug, PartialEq, Serialize)]
    pub struct Vector3 {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    #[derive(Clone, Copy, Debug, PartialEq, Serialize)]
    pub struct Quaternion {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }

    #[derive(Clone, Copy, Debug, PartialEq, Serialize)]
    pub struct Pose {
        pub position: Vector3,
        pub orientation: Quaternion,
    }

    impl Pose {
        /// At `(x, y, z)`, turned by `yaw` radians about z.
        pub fn at(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
            let (s, c) = (yaw / 2.0).sin_cos();
            Pose {
                position: Vector3 { x, y, z },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: s,
                    w: c,
                },
            }
        }
    }

    #[derive(Clone, Copy, Debug, PartialEq, Serialize)]
    pub struct Color {
        pub r: f64,
        pub g: f64,
        pub b: f64,
        pub a: f64,
    }

    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct LinePrimitive {
        /// 2: LINE_LIST (pairs of points).
        #[serde(rename = "type")]
        pub kind: u8,
        pub pose: Pose,
        pub thickness: f64,
        pub scale_invariant: bool,
        pub points: Vec<Vector3>,
        pub color: Color,
        pub colors: Vec<Color>,
        pub indices: Vec<u32>,
    }

    /// A cube or a sphere.
    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct SizedPrimitive {
        pub pose: Pose,
        pub size: Vector3,
        pub color: Color,
    }

    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct CylinderPrimitive {
        pub pose: Pose,
        pub size: Vector3,
        pub bottom_scale: f64,
        pub top_scale: f64,
        pub color: Color,
    }

    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct ArrowPrimitive {
        pub pose: Pose,
        pub shaft_length: f64,
        pub shaft_diameter: f64,
        pub head_length: f64,
        pub head_diameter: f64,
        pub color: Color,
    }

    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct TextPrimitive {
        pub pose: Pose,
        pub billboard: bool,
        pub font_size: f64,
        pub scale_invariant: bool,
        pub color: Color,
        pub text: String,
    }

    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct SceneEntity {
        pub timestamp: Time,
        pub frame_id: String,
        pub id: String,
        /// Zero: until replaced or deleted.
        pub lifetime: Time,
        pub frame_locked: bool,
        pub arrows: Vec<ArrowPrimitive>,
        pub cubes: Vec<SizedPrimitive>,
        pub spheres: Vec<SizedPrimitive>,
        pub cylinders: Vec<CylinderPrimitive>,
        pub lines: Vec<LinePrimitive>,
        pub texts: Vec<TextPrimitive>,
    }

    impl SceneEntity {
        /// An entity without primitives yet, for ever.
        pub fn new(time_ns: u64, frame_id: &str, id: &str) -> SceneEntity {
            SceneEntity {
                timestamp: Time::from_ns(time_ns),
                frame_id: frame_id.to_owned(),
                id: id.to_owned(),
                lifetime: Time { sec: 0, nsec: 0 },
                frame_locked: false,
                arrows: Vec::new(),
                cubes: Vec::new(),
                spheres: Vec::new(),
                cylinders: Vec::new(),
                lines: Vec::new(),
                texts: Vec::new(),
            }
        }
    }

    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct SceneEntityDeletion {
        pub timestamp: Time,
        /// 1: ALL (every entity of the topic).
        #[serde(rename = "type")]
        pub kind: u8,
        pub id: String,
    }

    /// A `foxglove.SceneUpdate`.
    #[derive(Clone, Debug, PartialEq, Serialize)]
    pub struct SceneUpdate {
        pub deletions: Vec<SceneEntityDeletion>,
        pub entities: Vec<SceneEntity>,
    }

    impl SceneUpdate {
        /// The JSON message.
        pub fn to_json(&self) -> String {
            // Plain structs of numbers, strings and lists always serialise.
            serde_json::to_string(self).unwrap_or_default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_naming_its_title() {
        for name in [
            POINT_CLOUD,
            RAW_IMAGE,
            CAMERA_CALIBRATION,
            FRAME_TRANSFORM,
            SCENE_UPDATE,
        ] {
            let text = schema_text(name).expect("known schema");
            let v: serde_json::Value = serde_json::from_str(&text).expect("schema is JSON");
            assert_eq!(v["title"], name);
        }
        assert!(schema_text("foxglove.Nope").is_none());
    }

    #[test]
    fn a_point_cloud_holds_its_points_in_base64() {
        let mut data = Vec::new();
        point_data(
            [([1.0f32, -2.0, 0.5], [1u8, 2, 3, 255])].into_iter(),
            &mut data,
        );
        let mut json = String::new();
        point_cloud(&mut json, "field", 1_500_000_000, &data);
        let v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
        assert_eq!(v["timestamp"]["sec"], 1);
        assert_eq!(v["timestamp"]["nsec"], 500_000_000);
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(v["data"].as_str().expect("data"))
            .expect("base64");
        assert_eq!(bytes.len(), POINT_STRIDE);
        assert_eq!(f32::from_le_bytes(bytes[4..8].try_into().expect("4")), -2.0);
        assert_eq!(&bytes[12..], &[1, 2, 3, 255]);
    }

    #[test]
    fn a_scene_update_has_the_fields_its_schema_names() {
        let mut entity = scene::SceneEntity::new(3, "field", "lines");
        entity.spheres.push(scene::SizedPrimitive {
            pose: scene::Pose::at(1.0, 2.0, 0.1, 0.0),
            size: scene::Vector3 {
                x: 0.1,
                y: 0.1,
                z: 0.1,
            },
            color: scene::Color {
                r: 1.0,
                g: 0.5,
                b: 0.0,
                a: 1.0,
            },
        });
        let update = scene::SceneUpdate {
            deletions: Vec::new(),
            entities: vec![entity],
        };
        let v: serde_json::Value = serde_json::from_str(&update.to_json()).expect("JSON");
        let schema: serde_json::Value =
            serde_json::from_str(&schema_text(SCENE_UPDATE).expect("schema")).expect("JSON");
        let entity_props = &schema["properties"]["entities"]["items"]["properties"];
        for key in v["entities"][0].as_object().expect("object").keys() {
            assert!(entity_props.get(key).is_some(), "{key} not in the schema");
        }
        assert_eq!(v["entities"][0]["spheres"][0]["pose"]["position"]["y"], 2.0);
    }
}
