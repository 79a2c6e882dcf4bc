//! The Foxglove messages published for viewing: `foxglove.SceneUpdate` and `foxglove.Grid`.
//!
//! Field names, nesting and encodings follow the official Foxglove JSON schemas (npm
//! `@foxglove/schemas`, generated from foxglove-sdk `schemas/jsonschema/`); the test
//! `tests/tests/mcap_foxglove_schemas.rs` validates what we write against those official schemas.
//! Only the parts we publish are typed; the other primitive lists are always empty.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arrays::Bytes;

/// `time`: seconds and nanoseconds since an epoch (here: simulated time since t = 0).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Timestamp {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, 0 ..= 999 999 999.
    pub nsec: u32,
}

impl Timestamp {
    /// The timestamp of simulated time `t_s` (negative or non-finite times map to 0).
    pub fn from_seconds(t_s: f64) -> Self {
        let ns = seconds_to_ns(t_s);
        Self { sec: (ns / 1_000_000_000) as u32, nsec: (ns % 1_000_000_000) as u32 }
    }
}

/// Simulated time in s as integer nanoseconds (the MCAP log time); negative or NaN → 0.
pub fn seconds_to_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 { (t_s * 1e9).round() as u64 } else { 0 }
}

/// `duration`: signed seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, 0 ..= 999 999 999.
    pub nsec: u32,
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// `foxglove.Vector2`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector2 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    /// x value.
    pub x: f64,
    /// y value.
    pub y: f64,
    /// z value.
    pub z: f64,
    /// w value.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    /// Position, m.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `foxglove.Color`, components in 0 ..= 1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha.
    pub a: f64,
}

/// `foxglove.SpherePrimitive`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SpherePrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Diameter along each axis, m.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// `foxglove.KeyValuePair`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeyValuePair {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `foxglove.SceneEntity` (only spheres are published; the other lists stay empty).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntity {
    /// Time of the entity.
    pub timestamp: Timestamp,
    /// Frame of reference.
    pub frame_id: String,
    /// Entity id, unique on the topic.
    pub id: String,
    /// Zero: visible until replaced.
    pub lifetime: Duration,
    /// Whether the entity moves with its frame.
    pub frame_locked: bool,
    /// User metadata.
    pub metadata: Vec<KeyValuePair>,
    /// Arrows (unused, empty).
    pub arrows: Vec<serde_json::Value>,
    /// Cubes (unused, empty).
    pub cubes: Vec<serde_json::Value>,
    /// Spheres.
    pub spheres: Vec<SpherePrimitive>,
    /// Cylinders (unused, empty).
    pub cylinders: Vec<serde_json::Value>,
    /// Lines (unused, empty).
    pub lines: Vec<serde_json::Value>,
    /// Triangles (unused, empty).
    pub triangles: Vec<serde_json::Value>,
    /// Texts (unused, empty).
    pub texts: Vec<serde_json::Value>,
    /// Models (unused, empty).
    pub models: Vec<serde_json::Value>,
}

/// `foxglove.SceneEntityDeletion`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntityDeletion {
    /// Only entities earlier than this are deleted.
    pub timestamp: Timestamp,
    /// 0 = MATCHING_ID, 1 = ALL.
    #[serde(rename = "type")]
    pub kind: u8,
    /// Id to delete when `type` is 0.
    pub id: String,
}

/// `foxglove.SceneUpdate`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneUpdate {
    /// Entities to delete.
    pub deletions: Vec<SceneEntityDeletion>,
    /// Entities to add or replace.
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.PackedElementField`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PackedElementField {
    /// Field name.
    pub name: String,
    /// Byte offset within a cell.
    pub offset: u32,
    /// `foxglove.NumericType`: 7 = FLOAT32, 8 = FLOAT64, …
    #[serde(rename = "type")]
    pub kind: u8,
}

/// `foxglove.NumericType` FLOAT32.
pub const NUMERIC_FLOAT32: u8 = 7;

/// `foxglove.Grid`: a 2-D slice of a field, cells in row-major (y-major) order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Grid {
    /// Time of the slice.
    pub timestamp: Timestamp,
    /// Frame of reference.
    pub frame_id: String,
    /// Corner of the grid; the grid lies in the pose's x–y plane.
    pub pose: Pose,
    /// Number of columns (cells along x).
    pub column_count: u32,
    /// Cell size along x and y, m.
    pub cell_size: Vector2,
    /// Bytes between rows.
    pub row_stride: u32,
    /// Bytes between cells in a row.
    pub cell_stride: u32,
    /// Fields packed in each cell.
    pub fields: Vec<PackedElementField>,
    /// Cell data, base64.
    pub data: Bytes,
}

/// Colour of size class `class` (0 = finest): a fixed, colour-blind-safe palette (Okabe–Ito).
pub fn size_class_color(class: u32) -> Color {
    const PALETTE: [(f64, f64, f64); 6] = [
        (0.902, 0.624, 0.0),
        (0.337, 0.706, 0.914),
        (0.835, 0.369, 0.0),
        (0.0, 0.620, 0.451),
        (0.800, 0.475, 0.655),
        (0.941, 0.894, 0.259),
    ];
    let (r, g, b) = PALETTE[class as usize % PALETTE.len()];
    Color { r, g, b, a: 1.0 }
}

/// A scene update with one entity per size class, holding a sphere per particle.
///
/// `positions_m` is interleaved xyz (3 per particle), `orientations` xyzw (4 per particle, or
/// empty for identity), `diameters_m` and `class_of` one per particle. Returns `None` when the
/// array lengths disagree.
pub fn particles_scene_update(
    t_s: f64,
    frame_id: &str,
    positions_m: &[f64],
    orientations: &[f64],
    diameters_m: &[f64],
    class_of: &[u32],
) -> Option<SceneUpdate> {
    let n = diameters_m.len();
    if positions_m.len() != 3 * n
        || class_of.len() != n
        || !(orientations.is_empty() || orientations.len() == 4 * n)
    {
        return None;
    }
    let timestamp = Timestamp::from_seconds(t_s);
    let n_class = class_of.iter().copied().max().map_or(0, |m| m as usize + 1);
    let mut entities: Vec<SceneEntity> = (0..n_class)
        .map(|c| SceneEntity {
            timestamp,
            frame_id: frame_id.to_string(),
            id: format!("size-class-{c}"),
            metadata: vec![KeyValuePair { key: "size_class".into(), value: c.to_string() }],
            ..SceneEntity::default()
        })
        .collect();
    for p in 0..n {
        let orientation = if orientations.is_empty() {
            Quaternion::default()
        } else {
            let q = &orientations[4 * p..4 * p + 4];
            Quaternion { x: q[0], y: q[1], z: q[2], w: q[3] }
        };
        let d = diameters_m[p];
        entities[class_of[p] as usize].spheres.push(SpherePrimitive {
            pose: Pose {
                position: Vector3 {
                    x: positions_m[3 * p],
                    y: positions_m[3 * p + 1],
                    z: positions_m[3 * p + 2],
                },
                orientation,
            },
            size: Vector3 { x: d, y: d, z: d },
            color: size_class_color(class_of[p]),
        });
    }
    Some(SceneUpdate { deletions: Vec::new(), entities })
}

/// A grid of one f32 field, `columns` × `rows` values in row-major order (x fastest), lying in
/// the plane through `corner_m` spanned by world x and y (our x streamwise, y vertical).
/// Returns `None` when `values.len() != columns * rows`.
pub fn field_grid(
    t_s: f64,
    frame_id: &str,
    field: &str,
    corner_m: [f64; 3],
    cell_m: [f64; 2],
    columns: u32,
    rows: u32,
    values: &[f32],
) -> Option<Grid> {
    if values.len() != columns as usize * rows as usize {
        return None;
    }
    let mut data = Vec::with_capacity(values.len() * 4);
    for v in values {
        data.extend_from_slice(&v.to_le_bytes());
    }
    Some(Grid {
        timestamp: Timestamp::from_seconds(t_s),
        frame_id: frame_id.to_string(),
        pose: Pose {
            position: Vector3 { x: corner_m[0], y: corner_m[1], z: corner_m[2] },
            orientation: Quaternion::default(),
        },
        column_count: columns,
        cell_size: Vector2 { x: cell_m[0], y: cell_m[1] },
        row_stride: 4 * columns,
        cell_stride: 4,
        fields: vec![PackedElementField {
            name: field.to_string(),
            offset: 0,
            kind: NUMERIC_FLOAT32,
        }],
        data: Bytes(data),
    })
}
