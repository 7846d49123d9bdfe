//! State files: a component's mutable state on disk, so that a restarted process resumes
//! (issue 12 item 3; like PX4's dataman for the mission).
//!
//! One file per component of a flight, [`state_file_name`] in the flight's run directory,
//! JSON:
//!
//! ```json
//! {"format": "amtc-component-state", "version": 1, "flight": "<scenario name>",
//!  "component": "high_level", "saved_at_s": 12.34, "state": { … }}
//! ```
//!
//! `state` is the component's [`HighLevelState`] or [`AdaptationState`] (mutable state
//! only: a state file never carries gains, designs or the mission's geofence — those come
//! from the flight's configuration at the restart). Times inside are on the flight's
//! global clock (`saved_at_s` too): a process's local clock plus the offset it was given.
//! Written atomically (a temporary file in the same directory, then renamed over the old
//! one), so a reader sees the previous state or the new one, never half a file.
//! Checked on load: format, version, flight and component must match, and the state must
//! fit the component built from the configuration; any mismatch is one typed
//! [`AmtcError::Config`] naming the file, the field and the value, and nothing changes.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::HighLevelState;
use crate::adaptation::AdaptationState;
use crate::error::{AmtcError, Result};

/// `format` of a state file.
pub const STATE_FORMAT: &str = "amtc-component-state";
/// `version` of the state files this build writes and reads.
pub const STATE_VERSION: u32 = 1;
/// Components whose state is persisted (the others resynchronise from the bus).
pub const PERSISTED_COMPONENTS: [&str; 2] = ["high_level", "adaptation"];
/// Smallest simulated time between two writes of the adaptation's state while a
/// transition is being adapted, s (it is also written as soon as the transition ends).
pub const ADAPTATION_PERSIST_INTERVAL_S: f64 = 1.0;

/// File name of component `component`'s state in the run directory.
pub fn state_file_name(component: &str) -> String {
    format!("{component}.state.json")
}

/// A component's persisted state (the `state` of a state file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ComponentState {
    /// The planner box.
    HighLevel(HighLevelState),
    /// The adaptation mechanism.
    Adaptation(AdaptationState),
}

#[derive(Serialize)]
struct FileOut<'a> {
    format: &'a str,
    version: u32,
    flight: &'a str,
    component: &'a str,
    saved_at_s: f64,
    state: &'a ComponentState,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileIn {
    format: serde_json::Value,
    version: serde_json::Value,
    flight: String,
    component: String,
    saved_at_s: f64,
    state: serde_json::Value,
}

/// A state file read back: its state (times on the global clock) and when it was saved.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedState {
    /// The state.
    pub state: ComponentState,
    /// Global time of the save, s.
    pub saved_at_s: f64,
}

fn file_error(path: &Path, field: &str, value: impl std::fmt::Display, why: &str) -> AmtcError {
    AmtcError::config(path.display().to_string(), field, value, why)
}

impl ComponentState {
    /// Move every time in the state by `dt_s`.
    pub fn shift_times(&mut self, dt_s: f64) {
        match self {
            ComponentState::HighLevel(s) => s.shift_times(dt_s),
            ComponentState::Adaptation(s) => s.shift_times(dt_s),
        }
    }
}

/// Write `state` of `component` of flight `flight` to `path`, atomically (see the module
/// docs). `saved_at_s` is the global time of the save.
///
/// # Errors
/// [`AmtcError::Config`] naming the file when it cannot be written (the old file, if any,
/// is then intact).
pub fn write_state_file(
    path: &Path,
    flight: &str,
    component: &str,
    saved_at_s: f64,
    state: &ComponentState,
) -> Result<()> {
    let body = FileOut {
        format: STATE_FORMAT,
        version: STATE_VERSION,
        flight,
        component,
        saved_at_s,
        state,
    };
    let text = serde_json::to_string(&body)
        .map_err(|e| file_error(path, "state", "unserialisable", &e.to_string()))?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let io = |e: std::io::Error| file_error(path, "file", "not written", &e.to_string());
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        // No fsync: the rename is atomic against the process's death (what a restart
        // needs); a crash of the machine may lose the last write, and a flush per write
        // would cost the adaptation's loop milliseconds.
        f.write_all(text.as_bytes()).map_err(io)?;
    }
    std::fs::rename(&tmp, path).map_err(io)
}

/// Read the state file `path` of `component` of flight `flight` and check its header.
///
/// # Errors
/// [`AmtcError::Config`] naming the file and the field: unreadable, not JSON, another
/// format or version, another flight or component, or a state of the wrong shape.
pub fn read_state_file(path: &Path, flight: &str, component: &str) -> Result<LoadedState> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| file_error(path, "file", "unreadable", &e.to_string()))?;
    let f: FileIn = serde_json::from_str(&text)
        .map_err(|e| file_error(path, "file", "not a state file", &format!("{e}")))?;
    if f.format.as_str() != Some(STATE_FORMAT) {
        return Err(file_error(
            path,
            "format",
            &f.format,
            &format!("expected {STATE_FORMAT:?}"),
        ));
    }
    if f.version.as_u64() != Some(u64::from(STATE_VERSION)) {
        return Err(file_error(
            path,
            "version",
            &f.version,
            &format!("this build reads version {STATE_VERSION}"),
        ));
    }
    if f.flight != flight {
        return Err(file_error(
            path,
            "flight",
            &f.flight,
            &format!("the state of another flight (this one is {flight:?})"),
        ));
    }
    if f.component != component {
        return Err(file_error(
            path,
            "component",
            &f.component,
            &format!("the state of another component (this one is {component:?})"),
        ));
    }
    if !f.saved_at_s.is_finite() {
        return Err(file_error(
            path,
            "saved_at_s",
            f.saved_at_s,
            "must be finite",
        ));
    }
    let bad = |e: serde_json::Error| file_error(path, "state", "malformed", &e.to_string());
    let state = match component {
        "high_level" => ComponentState::HighLevel(serde_json::from_value(f.state).map_err(bad)?),
        "adaptation" => ComponentState::Adaptation(serde_json::from_value(f.state).map_err(bad)?),
        other => {
            return Err(file_error(
                path,
                "component",
                other,
                "this component keeps no state file",
            ))
        }
    };
    Ok(LoadedState {
        state,
        saved_at_s: f.saved_at_s,
    })
}
