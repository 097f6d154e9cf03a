//! In-process closed-loop simulator of a scenario file (shared/scenarios/FORMAT.md and its
//! extension config/scenarios/FORMAT.md): IBVS, PBVS and 2.5D, fed by exact geometry or by
//! images (any homography estimator), with pixel noise and velocity saturation.
//!
//! The output is the CSV of FORMAT.md (header + rows) and a summary. Points that leave the
//! image or go behind the camera during a run are reported, never a crash; bad input is an
//! error naming its field.

pub(crate) mod camera_spec;
mod run;
pub mod scenario;

use serde::Serialize;
use serde_json::Value;
use thiserror::Error;

use crate::error::ControlError;
pub use run::run;
pub use scenario::{FeatureSource, IbvsDepthKind, LawKind, Scenario};

/// Why a scenario could not be run.
#[derive(Debug, Error)]
pub enum SimError {
    /// The file is not a JSON object.
    #[error("scenario is not valid: {0}")]
    Json(String),
    /// A field is missing, unknown, of the wrong type or out of its domain.
    #[error("scenario field `{field}`: {message}")]
    Field { field: String, message: String },
    /// The control crate refused the configuration.
    #[error("{0}")]
    Control(#[from] ControlError),
    /// A stereo-rig scenario failed (control::stereo).
    #[error("{0}")]
    Rig(#[from] crate::stereo::RigError),
}

/// The output of any scenario: monocular (this module) or stereo rig (control::stereo).
#[derive(Debug, Clone)]
pub enum ScenarioOutput {
    Mono(SimOutput),
    Rig(crate::stereo::RigRunOutput),
}

impl ScenarioOutput {
    pub fn header(&self) -> &[String] {
        match self {
            ScenarioOutput::Mono(o) => &o.header,
            ScenarioOutput::Rig(o) => &o.header,
        }
    }

    pub fn rows(&self) -> &[Vec<Option<f64>>] {
        match self {
            ScenarioOutput::Mono(o) => &o.rows,
            ScenarioOutput::Rig(o) => &o.rows,
        }
    }

    pub fn converged(&self) -> bool {
        match self {
            ScenarioOutput::Mono(o) => o.summary.converged,
            ScenarioOutput::Rig(o) => o.summary.converged,
        }
    }

    /// The summary as JSON.
    pub fn summary_json(&self) -> serde_json::Result<Value> {
        match self {
            ScenarioOutput::Mono(o) => serde_json::to_value(&o.summary),
            ScenarioOutput::Rig(o) => serde_json::to_value(&o.summary),
        }
    }
}

/// Runs any scenario: a `rig` one through `control::stereo::run_rig_scenario`, the others here.
pub fn run_any(value: &Value) -> Result<ScenarioOutput, SimError> {
    if is_rig_scenario(value) {
        return Ok(ScenarioOutput::Rig(crate::stereo::run_rig_scenario(value)?));
    }
    run_json(value).map(ScenarioOutput::Mono)
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct SimOutput {
    /// CSV header (FORMAT.md, "Output: CSV").
    pub header: Vec<String>,
    /// One row per iteration; `None` is an empty field.
    pub rows: Vec<Vec<Option<f64>>>,
    pub summary: Summary,
}

/// Summary of a run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    pub name: String,
    pub law: String,
    /// Rows written (iterations run).
    pub iterations: usize,
    /// Final max image error (noise-free pixels) below the scenario's `convergence_px`.
    pub converged: bool,
    /// ||e|| of the first and the last row.
    pub initial_error_norm: f64,
    pub final_error_norm: f64,
    /// Largest distance between a noise-free point and its goal in the last row (pixels).
    pub final_image_error_px: f64,
    /// |c*t_c| at the end (metres) and the rotation angle of c*R_c (degrees).
    pub final_translation_error_m: f64,
    pub final_rotation_error_deg: f64,
    /// Distinct points that left the image at some iteration, and the first such iteration.
    pub points_left_image: usize,
    pub first_left_image_iteration: Option<usize>,
    /// Distinct points that went behind the camera at some iteration.
    pub points_behind_camera: usize,
    /// Camera retreat: the largest increase of tz (cMo) above its initial value (metres).
    pub camera_retreat_m: f64,
    /// 2.5D: largest distance (pixels) of the control point from the straight image segment
    /// between its initial and its desired position; `None` for other laws.
    pub control_point_line_deviation_px: Option<f64>,
    /// Why the loop stopped early (a law error, a point behind the camera for image features).
    pub stopped: Option<String>,
}

/// Parses the text of a scenario file. JSON has no NaN or infinity, so a file holding one
/// fails here, in the JSON parser, not in the field-by-field reading; the error then names the
/// field whose value is being read at the failing position (the last key before it), with
/// the line and column: ``scenario field `gain`: not a JSON value at line 12 column 10 (`NaN,`)``.
pub fn parse_text(text: &str) -> Result<Value, SimError> {
    serde_json::from_str(text).map_err(|e| {
        let offset = text
            .split_inclusive('\n')
            .take(e.line().saturating_sub(1))
            .map(str::len)
            .sum::<usize>()
            + e.column().saturating_sub(1);
        let offset = (0..=offset.min(text.len()))
            .rev()
            .find(|&k| text.is_char_boundary(k))
            .unwrap_or(0);
        let token: String = text[offset..]
            .chars()
            .take_while(|c| !c.is_whitespace())
            .take(12)
            .collect();
        match last_key_before(&text[..offset]) {
            Some(field) => SimError::Field {
                field,
                message: format!(
                    "not a JSON value at line {} column {} (`{token}`; JSON has no NaN or \
                     infinity): {e}",
                    e.line(),
                    e.column()
                ),
            },
            None => SimError::Json(e.to_string()),
        }
    })
}

/// The last object key (`"key" :`) in `text`.
fn last_key_before(text: &str) -> Option<String> {
    let colon = text.rfind(':')?;
    let before = text[..colon].trim_end();
    let inner = before.strip_suffix('"')?;
    let start = inner.rfind('"')?;
    Some(inner[start + 1..].to_string())
}

/// Runs a scenario given as JSON. A scenario with `rig` is a stereo-rig task: it is not run
/// here but reported as such (see [`is_rig_scenario`]) so the caller dispatches it.
pub fn run_json(value: &Value) -> Result<SimOutput, SimError> {
    if is_rig_scenario(value) {
        return Err(SimError::Field {
            field: "rig".into(),
            message: "stereo-rig scenarios are run by control::stereo".into(),
        });
    }
    let scenario = Scenario::from_json(value)?;
    run(&scenario)
}

/// True when the scenario describes a stereo-rig task (FORMAT.md, "Stereo rig").
pub fn is_rig_scenario(value: &Value) -> bool {
    value.get("rig").is_some()
}

/// Writes the CSV text (empty fields for `None`, shortest round-trip formatting for numbers).
pub fn write_csv<W: std::io::Write>(out: &SimOutput, w: &mut W) -> std::io::Result<()> {
    write_csv_rows(&out.header, &out.rows, w)
}

/// [`write_csv`] for any header and rows.
pub fn write_csv_rows<W: std::io::Write>(
    header: &[String],
    rows: &[Vec<Option<f64>>],
    w: &mut W,
) -> std::io::Result<()> {
    writeln!(w, "{}", header.join(","))?;
    let mut line = String::new();
    for row in rows {
        line.clear();
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            if let Some(v) = v {
                use std::fmt::Write as _;
                let _ = write!(line, "{v}");
            }
        }
        writeln!(w, "{line}")?;
    }
    Ok(())
}
