//! Ports: named, sized inputs and outputs of a component, and the caller-owned views
//! ([`Inputs`], [`Outputs`]) a component computes from and into (SPEC §1, §8).

use super::*;

/// A named, sized port of a component.
///
/// For an **input**, `default` makes the port optional: left unconnected, it reads the
/// default forever. For an **output**, `default` is its value before the component first
/// writes it (zeros otherwise) — e.g. the plant's initial state, so that a consumer fired
/// before the plant at tick 0 sees `x(0)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PortSpec {
    /// Port name, unique among the component's inputs (or outputs); no `.`.
    pub name: Cow<'static, str>,
    /// Number of `f64` elements (≥ 1).
    pub size: usize,
    /// Default (input) or initial (output) value; its length must equal `size`.
    pub default: Option<Cow<'static, [f64]>>,
}

impl PortSpec {
    /// A required port (usable in `const` port tables).
    pub const fn new(name: &'static str, size: usize) -> Self {
        PortSpec {
            name: Cow::Borrowed(name),
            size,
            default: None,
        }
    }

    /// A port with a default value; its size is the default's length.
    pub const fn optional(name: &'static str, default: &'static [f64]) -> Self {
        PortSpec {
            name: Cow::Borrowed(name),
            size: default.len(),
            default: Some(Cow::Borrowed(default)),
        }
    }

    /// A required port with a name built at run time.
    pub fn owned(name: impl Into<String>, size: usize) -> Self {
        PortSpec {
            name: Cow::Owned(name.into()),
            size,
            default: None,
        }
    }

    /// The same port with a default value computed at run time (e.g. an initial state).
    pub fn with_default(mut self, default: Vec<f64>) -> Self {
        self.default = Some(Cow::Owned(default));
        self
    }

    /// True when the port has a default value.
    pub fn is_optional(&self) -> bool {
        self.default.is_some()
    }
}

/// Index of the port called `name` in a port table (for generic components that bind
/// ports by name once, at construction or in [`Component::init`]).
pub fn port_index(ports: &[PortSpec], name: &str) -> Option<usize> {
    ports.iter().position(|p| p.name == name)
}

/// Number of base ticks in a component period given in seconds.
///
/// # Errors
/// [`AmtcError::Config`] when either value is not positive and finite, or when `period_s`
/// is not an integer multiple of `base_dt_s` (to 1e-9 relative).
pub fn period_ticks_from_s(period_s: f64, base_dt_s: f64) -> Result<u32> {
    if !positive(base_dt_s) {
        return Err(AmtcError::config(
            DEFAULT_SOURCE,
            "base_dt_s",
            base_dt_s,
            "must be positive and finite",
        ));
    }
    if !positive(period_s) {
        return Err(AmtcError::config(
            DEFAULT_SOURCE,
            "period_s",
            period_s,
            "must be positive and finite",
        ));
    }
    let ratio = period_s / base_dt_s;
    let n = ratio.round();
    if !((ratio - n).abs() <= 1e-9 * n && n >= 1.0 && n <= f64::from(u32::MAX)) {
        return Err(AmtcError::config(
            DEFAULT_SOURCE,
            "period_s",
            period_s,
            format!("must be a whole multiple (1 ..= u32::MAX) of base_dt_s = {base_dt_s}; ratio is {ratio}"),
        ));
    }
    Ok(n as u32)
}

/// Position of a port's elements inside a buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub(crate) struct Span {
    pub(crate) start: usize,
    pub(crate) len: usize,
}

impl Span {
    pub(crate) fn range(self) -> Range<usize> {
        self.start..self.start + self.len
    }
}

/// The input values of one component for one firing, by port index (the order of
/// [`Component::inputs`]). Sizes are checked at build time, so for a port the component
/// declared, `get` returns exactly the declared number of elements.
pub struct Inputs<'a> {
    pub(crate) data: &'a [f64],
    pub(crate) spans: &'a [Span],
    pub(crate) specs: &'a [PortSpec],
}

impl<'a> Inputs<'a> {
    /// Number of input ports.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// True when the component has no inputs.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Values of input `port`, or `None` if there is no such port.
    pub fn try_get(&self, port: usize) -> Option<&'a [f64]> {
        let span = self.spans.get(port)?;
        self.data.get(span.range())
    }

    /// Values of input `port`; an empty slice if there is no such port (never panics).
    pub fn get(&self, port: usize) -> &'a [f64] {
        self.try_get(port).unwrap_or(&[])
    }

    /// Input `port` as a fixed-size vector, or `None` if the port is missing or not of size `N`.
    pub fn vector<const N: usize>(&self, port: usize) -> Option<SVector<f64, N>> {
        let s = self.try_get(port)?;
        if s.len() == N {
            Some(SVector::<f64, N>::from_column_slice(s))
        } else {
            None
        }
    }

    /// First element of input `port`, or `None` if the port is missing.
    pub fn scalar(&self, port: usize) -> Option<f64> {
        self.try_get(port)?.first().copied()
    }

    /// Values of the input called `name` (a linear search: prefer indices in `step`).
    pub fn by_name(&self, name: &str) -> Option<&'a [f64]> {
        self.try_get(port_index(self.specs, name)?)
    }
}

/// The output buffers of one component for one firing, by port index (the order of
/// [`Component::outputs`]). They hold the values of the previous firing until overwritten;
/// an output not written in a firing keeps its previous value.
pub struct Outputs<'a> {
    pub(crate) data: &'a mut [f64],
    pub(crate) spans: &'a [Span],
    pub(crate) specs: &'a [PortSpec],
}

impl<'a> Outputs<'a> {
    /// Number of output ports.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// True when the component has no outputs.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Current (previous firing's) values of output `port`.
    pub fn get(&self, port: usize) -> &[f64] {
        match self.spans.get(port) {
            Some(span) => self.data.get(span.range()).unwrap_or(&[]),
            None => &[],
        }
    }

    /// Mutable values of output `port`, or `None` if there is no such port.
    pub fn try_get_mut(&mut self, port: usize) -> Option<&mut [f64]> {
        let span = *self.spans.get(port)?;
        self.data.get_mut(span.range())
    }

    /// Mutable values of output `port`; an empty slice if there is no such port (never panics).
    pub fn get_mut(&mut self, port: usize) -> &mut [f64] {
        self.try_get_mut(port).unwrap_or(&mut [])
    }

    /// Writes output `port`. Returns `false` (and writes nothing) if the port is missing or
    /// `values` has the wrong length.
    #[must_use]
    pub fn set(&mut self, port: usize, values: &[f64]) -> bool {
        match self.try_get_mut(port) {
            Some(dst) if dst.len() == values.len() => {
                dst.copy_from_slice(values);
                true
            }
            _ => false,
        }
    }

    /// Writes output `port` from a fixed-size vector (see [`Outputs::set`]).
    #[must_use]
    pub fn set_vector<const N: usize>(&mut self, port: usize, v: &SVector<f64, N>) -> bool {
        self.set(port, v.as_slice())
    }

    /// Writes a size-1 output `port` (see [`Outputs::set`]).
    #[must_use]
    pub fn set_scalar(&mut self, port: usize, v: f64) -> bool {
        self.set(port, &[v])
    }

    /// Index of the output called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        port_index(self.specs, name)
    }
}
