//! The component runtime: ports, components, the graph and its deterministic multi-rate
//! scheduler (SPEC §1, §8; STYLE.md "Architecture").
//!
//! Each box of SPEC §1 (VehicleLink, HighLevel, MidLevel, controller, adaptation) is a
//! [`Component`]: it declares named, sized input and output ports and a period in ticks of
//! one base clock, and computes in [`Component::step`] from caller-owned buffers. The
//! [`Graph`] is built from data ([`GraphConfig`]: `"plant.state" -> "ctl.state"`),
//! validated once, and then owns time:
//!
//! - **Firing.** Component `c` fires at every tick `t` with `t >= offset_c` and
//!   `(t − offset_c) % period_c == 0`; `time_s = t · base_dt_s` (a product, never a running
//!   sum, so time is exact and reproducible).
//! - **Order within a tick** is the order the components were added to the
//!   [`GraphBuilder`] (the order of the config's component list). An edge from a component
//!   added earlier to one added later is a *forward* edge: the consumer sees the value the
//!   producer wrote in this same tick. Any other edge (from a later component, or a
//!   component to itself) is a *feedback* edge: the consumer sees the value as it was before
//!   the producer fired this tick, i.e. its previous sample. [`Graph::edges`] reports which is
//!   which. The usual closed loop adds the controller before the plant: the controller reads
//!   the plant state of the start of the tick (feedback) and the plant integrates the tick
//!   with this tick's command (forward).
//! - **Zero-order hold.** An output keeps the last value its component wrote until that
//!   component fires (and writes) again; an input reads its source's output when its own
//!   component fires. A 10 Hz output read by a 50 Hz consumer is seen five ticks in a row.
//! - **No allocation, no panic in the tick.** All port buffers are allocated at build time;
//!   [`Graph::step_tick`] and [`Graph::run_ticks`] only copy slices and call `step`. Statuses
//!   ([`ComponentStatus`]) are returned, never panics. The one exception is the event log
//!   ([`Event`]): events are rare, so the log is a `Vec` reserved at build time that may grow
//!   (bounded; overflow is counted, not stored).
//! - **Plug-and-play.** A [`ComponentRegistry`] maps a config's `kind` to a factory, so which
//!   implementation fills a box is data ([`ComponentRegistry::build_graph`]);
//!   [`Graph::replace_component`] swaps one between ticks behind the same ports.
//! - **Snapshots.** [`Graph::snapshot`] captures every component's state, every output
//!   buffer, the statuses and the tick; [`Graph::restore`] puts them back, so a run restored
//!   at tick k and re-run is bit-identical to the original (reset, replay, Monte-Carlo).
//! - **Profiling** (opt-in, off by default). [`Graph::set_profiling`] times every
//!   component's `step` with [`Instant`] into per-component accumulators allocated when it is
//!   switched on (a call count, total and extreme times, and a fixed log-linear histogram,
//!   so the tick still never allocates); [`Graph::profile`] reports calls, mean, p50, p99
//!   and max per component. Off, it costs one branch per firing.

use std::any::Any;
use std::borrow::Cow;
use std::ops::Range;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::SVector;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};

use crate::error::{positive, AmtcError, Result};

/// Default source name in configuration errors of a graph.
const DEFAULT_SOURCE: &str = "graph";

/// Events kept before the caller drains them; further events are counted as dropped.
pub const EVENT_LOG_CAPACITY: usize = 1 << 16;

/// Events reserved at build time, so the first ones never allocate.
const EVENT_LOG_RESERVE: usize = 256;

mod builder;
mod component;
mod events;
mod graph;
mod ports;
mod profiling;
mod registry;

pub use builder::*;
pub use component::*;
pub use events::*;
pub use graph::*;
pub use ports::*;
pub use profiling::*;
pub use registry::*;

#[cfg(test)]
#[path = "runtime_tests.rs"]
pub(crate) mod tests;

#[cfg(test)]
#[path = "profile_tests.rs"]
mod profile_tests;
