//! Software-in-the-loop flight: the boxes of SPEC §1 as runtime components, the graph
//! that connects them, and the simulation that flies a scenario and records its log.
//!
//! Components (SPEC §1, §8), in firing order within a base-clock tick:
//! `high_level` (mission planner, [`HighLevel`]) → `mid_level` (trajectory generator,
//! [`MidLevel`]) → `controller` ([`ControllerBox`]) → `vehicle` ([`VehicleLink`], the
//! simulated plant). Edges toward a later component carry this tick's value; the others
//! (state → everything, task status → planner) are feedback edges and carry the value of
//! the previous tick, so at a control tick `t` the controller sees `x(t)` and the plant
//! then integrates `[t, t + h]` with `u(t)`.
//!
//! The planner ↔ mid-level protocol of SPEC §4 crosses ports as fixed-size messages
//! ([`TaskMsg`], [`StatusMsg`]) carrying a sequence number, so the same components run
//! unchanged when a middleware carries the ports.

use std::any::Any;
use std::sync::Arc;

use nalgebra::SMatrix;
use serde::Deserialize;

use crate::adaptation::ActivePlantModel;
use crate::adaptation::{
    AdaptationConfig, AdaptationCounts, AdaptationMechanism, AdaptationSwitch,
};
use crate::control::{AcmUpdateOutcome, ControlStatus, Controller};
use crate::control::{ActiveControlModel, GainScheduledController, ModeTransitionController};
use crate::control::{HoverLqr, LocalController, ModeMembership, SwitchedController};
use crate::error::{AmtcError, Result};
use crate::mission::task::{FailureReason, HeadingMode, Task, TaskKind, TaskStatus};
use crate::mission::{
    FailurePolicy, Geofence, Mission, MissionPlanner, PlannerEvent, ReplanHow, Section,
};
use crate::plant::vehicle::VehicleParams;
use crate::plant::wind::{Dryden, WindModel};
use crate::plant::PlantState;
use crate::plant::{Helicopter, PlantConfig, SimulatedVehicle};
use crate::runtime::{
    Component, ComponentStatus, Connection, EventKind, FactoryContext, Graph, GraphConfig,
    GraphSnapshot, InitContext, Inputs, OutputId, Outputs, PortSpec, StepContext,
};
use crate::state::{all_finite, ix, Input, State, Vec3, NU, NX, STATE_NAMES};
use crate::trajectory::{TrajectoryConfig, TrajectoryGenerator, TrimSchedule};

mod config;
mod controller_box;
mod graph;
mod high_level;
pub mod hold;
pub mod host;
mod messages;
mod mid_level;
mod monitor;
pub mod persist;
pub mod safety;
mod simulation;
mod vehicle_link;
pub mod wire;

pub use config::*;
pub use controller_box::*;
pub use graph::*;
pub use high_level::*;
pub use hold::*;
pub use messages::*;
pub use mid_level::*;
pub use monitor::*;
pub use safety::{BreachAction, CrashOrLanding, SafetyConfig};
pub use simulation::*;
pub use vehicle_link::*;

#[cfg(test)]
#[path = "simulation_tests.rs"]
mod tests;

#[cfg(test)]
#[path = "snapshot_tests.rs"]
mod snapshot_tests;

#[cfg(test)]
#[path = "persist_tests.rs"]
mod persist_tests;

#[cfg(test)]
#[path = "failsafe_tests.rs"]
mod failsafe_tests;

#[cfg(test)]
#[path = "safety_tests.rs"]
mod safety_tests;
