//! `amtc._core.McapWriter`: the flight log's MCAP file, written with the `mcap` crate
//! (LZ4 chunks). Python (`amtc.flight.mcaplog`) decides the schemas, the channels and
//! which column goes into which field; this writes the per-sample messages of a stretch
//! of rows in one call, so the ~11 messages per control step cost no Python work each.
//!
//! The numeric messages' JSON text is the text `json.dumps(msg, separators=(",", ":"))`
//! gives (floats as Python's `repr`, NaN and infinities as `null`): `push_py_float`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::sync::{Mutex, PoisonError};

use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

type McapFile = mcap::Writer<BufWriter<File>>;

/// How one field of a per-sample message is written from its column.
#[derive(Clone, Copy)]
enum Kind {
    /// A float (`repr`, or `null` when not finite).
    Num,
    /// An integer (the column's value truncated, as numpy's `astype(int64)`).
    Int,
    /// 1 when the column is above 0.5, else 0 (the saturation flags).
    Flag,
    /// The mode label whose code the column holds (labels given per call).
    Mode,
}

enum Plan {
    /// `{"timestamp":{…}` then `,"key":value` per field, then `}`.
    Fields {
        channel: u16,
        fields: Vec<(String, usize, Kind)>,
    },
    /// A `foxglove.PoseInFrame` in frame `ned`: position from three columns, orientation
    /// from the 3-2-1 Euler angles (roll, pitch, yaw columns).
    Pose {
        channel: u16,
        pos: [usize; 3],
        euler: [usize; 3],
    },
}

/// An MCAP file written as a flight goes (see `amtc.flight.mcaplog.McapLogWriter`).
#[pyclass(module = "amtc._core")]
pub struct McapWriter {
    /// In a mutex only for `Sync` (LZ4's encoder holds a raw pointer); every access is
    /// through `&mut self` (`Mutex::get_mut`), so it is never locked.
    w: Mutex<Option<McapFile>>,
    schemas: BTreeMap<String, u16>,
    plan: Vec<Plan>,
    text: String,
}

/// A value's kind by name (`num`, `int`, `flag`, `mode`); `what` names the caller in the
/// error ("CSV log: column").
fn parse_kind(kind: &str, what: &str) -> PyResult<Kind> {
    match kind {
        "num" => Ok(Kind::Num),
        "int" => Ok(Kind::Int),
        "flag" => Ok(Kind::Flag),
        "mode" => Ok(Kind::Mode),
        other => Err(PyValueError::new_err(format!("{what} kind {other:?}"))),
    }
}

/// The file of a writer (`&mut` access needs no locking; a poisoned mutex, which nothing
/// here can cause, still hands its value over).
fn file(w: &mut Mutex<Option<McapFile>>) -> &mut Option<McapFile> {
    w.get_mut().unwrap_or_else(PoisonError::into_inner)
}

/// The open file of a writer, or the error of one already finished or closed.
fn open_file(w: &mut Mutex<Option<McapFile>>) -> PyResult<&mut McapFile> {
    file(w)
        .as_mut()
        .ok_or_else(|| PyValueError::new_err("MCAP log: the file is already finished or closed"))
}

/// One message on a known channel, stamped `ns` (log and publish time).
fn put(w: &mut McapFile, channel: u16, ns: u64, data: &[u8]) -> PyResult<()> {
    let header = mcap::records::MessageHeader {
        channel_id: channel,
        sequence: 0,
        log_time: ns,
        publish_time: ns,
    };
    w.write_to_known_channel(&header, data).map_err(io_err)
}

fn io_err(e: impl std::fmt::Display) -> PyErr {
    PyOSError::new_err(format!("MCAP log: {e}"))
}

/// `repr(v)` of a Python float (shortest round-trip digits; exponent form below 1e-4
/// and from 1e16 on, two exponent digits at least), `null` when not finite.
pub fn push_py_float(out: &mut String, v: f64) {
    if !v.is_finite() {
        out.push_str("null");
        return;
    }
    if v == 0.0 {
        out.push_str(if v.is_sign_negative() { "-0.0" } else { "0.0" });
        return;
    }
    // repr's digits are the shortest that read back to `v`, and of those the nearest to
    // `v`, ties to even. `zmij` (Schubfach, serde_json's) gives the shortest length and
    // the nearest digits; only an exact tie could come out the other way (…212.25 →
    // …212.3), and it needs a value whose exact decimal expansion is that short
    // (`tie_possible`): for those, the correctly rounded form of that length (Rust's
    // exact `{:.*e}`, ties to even) is repr's.
    let mut buf = zmij::Buffer::new();
    let mut dig = [0u8; 40];
    let (mut nd, mut decpt) = decimal_digits(buf.format_finite(v), &mut dig);
    if tie_possible(v) {
        let mut sci = String::with_capacity(48);
        let _ = write!(sci, "{:.*e}", nd.saturating_sub(1), v);
        (nd, decpt) = decimal_digits(&sci, &mut dig);
    }
    // ASCII digits only.
    let digits = std::str::from_utf8(&dig[..nd]).unwrap_or("0");
    if v < 0.0 {
        out.push('-');
    }
    let n = digits.len() as i32;
    if -4 < decpt && decpt <= 16 {
        if decpt <= 0 {
            out.push_str("0.");
            for _ in 0..(-decpt) {
                out.push('0');
            }
            out.push_str(digits);
        } else if decpt >= n {
            out.push_str(digits);
            for _ in 0..(decpt - n) {
                out.push('0');
            }
            out.push_str(".0");
        } else {
            out.push_str(&digits[..decpt as usize]);
            out.push('.');
            out.push_str(&digits[decpt as usize..]);
        }
    } else {
        let exp = decpt - 1;
        out.push_str(&digits[..1]);
        if digits.len() > 1 {
            out.push('.');
            out.push_str(&digits[1..]);
        }
        let _ = write!(out, "e{}{:02}", if exp < 0 { '-' } else { '+' }, exp.abs());
    }
}

/// The significant digits of a number's text (fixed or exponent form, any sign) without
/// leading or trailing zeros, and the position of the decimal point: the value is
/// `0.d1d2… × 10^decpt`.
fn decimal_digits(text: &str, digits: &mut [u8; 40]) -> (usize, i32) {
    let text = text.trim_start_matches('-').as_bytes();
    let (mant, exp) = match text.iter().position(|&c| c == b'e' || c == b'E') {
        Some(k) => (
            &text[..k],
            std::str::from_utf8(&text[k + 1..])
                .ok()
                .and_then(|e| e.parse::<i32>().ok())
                .unwrap_or(0),
        ),
        None => (text, 0),
    };
    let int_len = mant.iter().position(|&c| c == b'.').unwrap_or(mant.len()) as i32;
    let mut n = 0usize;
    let mut lead = 0i32;
    for &c in mant {
        if c == b'.' {
            continue;
        }
        if n == 0 && c == b'0' {
            lead += 1;
            continue;
        }
        if n < digits.len() {
            digits[n] = c;
            n += 1;
        }
    }
    while n > 1 && digits[n - 1] == b'0' {
        n -= 1;
    }
    (n, int_len - lead + exp)
}

/// Whether `v`'s exact decimal expansion could be as short as 18 significant digits (so
/// that its shortest form could be an exact tie between two candidates): `v = m·2^e`
/// with m odd has `digits(m·5^-e)` significant digits for e < 0; integers below 2^53
/// are printed exactly. Conservative (a false "yes" only costs time).
fn tie_possible(v: f64) -> bool {
    let bits = v.abs().to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i64;
    let frac = bits & ((1u64 << 52) - 1);
    let (mut m, mut e) = if biased == 0 {
        (frac, -1074)
    } else {
        (frac | (1u64 << 52), biased - 1075)
    };
    if m == 0 {
        return false;
    }
    let tz = m.trailing_zeros();
    m >>= tz;
    e += i64::from(tz);
    if e >= 0 {
        return v.abs() >= 9_007_199_254_740_992.0;
    }
    (m as f64).log10() + (-e) as f64 * std::f64::consts::LOG10_2.mul_add(-1.0, 1.0) < 19.5
}

/// Flight time in ns as `max(0, round(t_s * 1e9))` (Python's round: ties to even).
fn ns_of(t_s: f64) -> u64 {
    let v = (t_s * 1e9).round_ties_even();
    if v > 0.0 {
        v as u64
    } else {
        0
    }
}

fn push_stamp(out: &mut String, ns: u64) {
    let _ = write!(
        out,
        "{{\"timestamp\":{{\"sec\":{},\"nsec\":{}}}",
        ns / 1_000_000_000,
        ns % 1_000_000_000
    );
}

/// The quaternion (x, y, z, w) of the 3-2-1 (yaw ψ, pitch θ, roll φ) rotation, body to NED.
fn quat_zyx(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (0.5 * phi).sin_cos();
    let (sp, cp) = (0.5 * theta).sin_cos();
    let (sy, cy) = (0.5 * psi).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

/// The per-sample messages of rows `range` of `a` (see `McapWriter::rows`).
fn write_rows(
    w: &mut McapFile,
    plan: &[Plan],
    text: &mut String,
    a: numpy::ndarray::ArrayView2<'_, f64>,
    time_col: usize,
    labels: &[String],
    range: std::ops::Range<usize>,
) -> PyResult<()> {
    for k in range {
        let row = a.row(k);
        let ns = ns_of(row[time_col]);
        for p in plan {
            text.clear();
            push_stamp(text, ns);
            let channel = match p {
                Plan::Fields { channel, fields } => {
                    for (key, col, kind) in fields {
                        text.push_str(key);
                        let v = row[*col];
                        match kind {
                            Kind::Num => push_py_float(text, v),
                            Kind::Int => {
                                let _ = write!(text, "{}", v as i64);
                            }
                            Kind::Flag => text.push(if v > 0.5 { '1' } else { '0' }),
                            Kind::Mode => {
                                let c = v as i64;
                                match usize::try_from(c).ok().and_then(|c| labels.get(c)) {
                                    Some(l) => text.push_str(l),
                                    None => text.push_str("\"none\""),
                                }
                            }
                        }
                    }
                    *channel
                }
                Plan::Pose {
                    channel,
                    pos,
                    euler,
                } => {
                    text.push_str(",\"frame_id\":\"ned\",\"pose\":{\"position\":{");
                    for (i, (name, c)) in ["x", "y", "z"].iter().zip(pos).enumerate() {
                        let _ = write!(text, "{}\"{name}\":", if i > 0 { "," } else { "" });
                        push_py_float(text, row[*c]);
                    }
                    text.push_str("},\"orientation\":{");
                    let q = quat_zyx(row[euler[0]], row[euler[1]], row[euler[2]]);
                    for (i, (name, v)) in ["x", "y", "z", "w"].iter().zip(q).enumerate() {
                        let _ = write!(text, "{}\"{name}\":", if i > 0 { "," } else { "" });
                        push_py_float(text, v);
                    }
                    text.push_str("}}");
                    *channel
                }
            };
            text.push('}');
            put(w, channel, ns, text.as_bytes())?;
        }
    }
    Ok(())
}

impl McapWriter {
    fn writer(&mut self) -> PyResult<&mut McapFile> {
        open_file(&mut self.w)
    }
}

#[pymethods]
impl McapWriter {
    /// Create `path` (truncating it), with the header's `library`; chunks compressed with
    /// LZ4 at `compression_level` (0: LZ4's default, the fast mode), or not at all with
    /// `None`.
    #[new]
    #[pyo3(signature = (path, library, compression_level = Some(0)))]
    fn new(path: &str, library: &str, compression_level: Option<u32>) -> PyResult<Self> {
        let f = File::create(path).map_err(|e| io_err(format!("{path}: {e}")))?;
        let opts = mcap::WriteOptions::new()
            .compression(compression_level.map(|_| mcap::Compression::Lz4))
            .compression_level(compression_level.unwrap_or(0))
            .profile("")
            .library(library);
        let w = opts
            .create(BufWriter::with_capacity(1 << 20, f))
            .map_err(io_err)?;
        Ok(McapWriter {
            w: Mutex::new(Some(w)),
            schemas: BTreeMap::new(),
            plan: Vec::new(),
            text: String::with_capacity(1024),
        })
    }

    /// Register a schema (`jsonschema` encoding); returns its id.
    fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> PyResult<u16> {
        let id = self
            .writer()?
            .add_schema(name, encoding, data)
            .map_err(io_err)?;
        self.schemas.insert(name.to_string(), id);
        Ok(id)
    }

    /// Register a channel on a registered schema; returns its id.
    fn add_channel(
        &mut self,
        topic: &str,
        schema_id: u16,
        message_encoding: &str,
    ) -> PyResult<u16> {
        self.writer()?
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(io_err)
    }

    /// One message (already encoded) at `log_time_ns` (also its publish time).
    fn message(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> PyResult<()> {
        put(self.writer()?, channel, log_time_ns, data)
    }

    /// Add a per-sample channel written by `rows`: `fields` are `(key, column, kind)`
    /// with kind `num`, `int`, `flag` or `mode`; `key` is the field's JSON key text.
    fn plan_fields(&mut self, channel: u16, fields: Vec<(String, usize, String)>) -> PyResult<()> {
        let mut out = Vec::with_capacity(fields.len());
        for (key, col, kind) in fields {
            let k = parse_kind(&kind, "MCAP log: field")?;
            out.push((format!(",{key}:"), col, k));
        }
        self.plan.push(Plan::Fields {
            channel,
            fields: out,
        });
        Ok(())
    }

    /// Add the per-sample `foxglove.PoseInFrame` channel: position columns (x, y, z) and
    /// Euler-angle columns (roll, pitch, yaw).
    fn plan_pose(&mut self, channel: u16, pos: [usize; 3], euler: [usize; 3]) {
        self.plan.push(Plan::Pose {
            channel,
            pos,
            euler,
        });
    }

    /// Write rows `start..end` of `rows` (time in column `time_col`): per row, every
    /// planned channel in plan order. `labels` are the mode codes' JSON texts. The
    /// formatting and compression run with the GIL released.
    #[pyo3(signature = (rows, time_col, labels, start, end))]
    fn rows(
        &mut self,
        py: Python<'_>,
        rows: PyReadonlyArray2<'_, f64>,
        time_col: usize,
        labels: Vec<String>,
        start: usize,
        end: usize,
    ) -> PyResult<()> {
        let a = rows.as_array();
        let (n, width) = a.dim();
        let bad_col = self.plan.iter().any(|p| match p {
            Plan::Fields { fields, .. } => fields.iter().any(|(_, c, _)| *c >= width),
            Plan::Pose { pos, euler, .. } => pos.iter().chain(euler).any(|c| *c >= width),
        });
        if end > n || start > end || time_col >= width || bad_col {
            return Err(PyValueError::new_err(format!(
                "MCAP log: rows {start}..{end} of a {n}×{width} array, or a column beyond it"
            )));
        }
        let w = open_file(&mut self.w)?;
        let plan = &self.plan;
        let text = &mut self.text;
        py.detach(|| write_rows(w, plan, text, a, time_col, &labels, start..end))
    }

    /// A metadata record `name` with string values.
    fn metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> PyResult<()> {
        let m = mcap::records::Metadata {
            name: name.to_string(),
            metadata: values,
        };
        self.writer()?.write_metadata(&m).map_err(io_err)
    }

    /// Write the summary and footer and close the file.
    fn finish(&mut self) -> PyResult<()> {
        if let Some(mut w) = file(&mut self.w).take() {
            w.finish().map_err(io_err)?;
            let mut inner = w.into_inner();
            std::io::Write::flush(&mut inner).map_err(io_err)?;
        }
        Ok(())
    }

    /// Close without a summary (after a failure; the file is then incomplete).
    fn close(&mut self) {
        if let Some(w) = file(&mut self.w).take() {
            drop(w.into_inner());
        }
    }
}

/// `repr(v)` of a Python float, `nan`, `inf` or `-inf` included (the CSV's text).
fn push_py_repr(out: &mut String, v: f64) {
    if v.is_nan() {
        out.push_str("nan");
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else {
        push_py_float(out, v);
    }
}

/// The CSV lines (each ending in `\n`) of `rows`, one column per `kinds` entry (`num`:
/// `repr`, `int`: the integer, `flag`: 1 above 0.5 else 0, `mode`: the label of the code
/// from `labels`, already quoted as the csv module would): the bytes the `csv` module
/// writes for the same values.
#[pyfunction]
fn csv_rows(
    py: Python<'_>,
    rows: PyReadonlyArray2<'_, f64>,
    kinds: Vec<String>,
    labels: Vec<String>,
) -> PyResult<String> {
    let a = rows.as_array();
    let (n, width) = a.dim();
    if kinds.len() > width {
        return Err(PyValueError::new_err(format!(
            "CSV log: {} columns asked of a {n}×{width} array",
            kinds.len()
        )));
    }
    let mut ks = Vec::with_capacity(kinds.len());
    for k in &kinds {
        ks.push(parse_kind(k, "CSV log: column")?);
    }
    Ok(py.detach(|| csv_text(a, &ks, &labels)))
}

fn csv_text(a: numpy::ndarray::ArrayView2<'_, f64>, ks: &[Kind], labels: &[String]) -> String {
    let n = a.nrows();
    let mut out = String::with_capacity(n * ks.len() * 20);
    for k in 0..n {
        let row = a.row(k);
        for (j, kind) in ks.iter().enumerate() {
            if j > 0 {
                out.push(',');
            }
            let v = row[j];
            match kind {
                Kind::Num => push_py_repr(&mut out, v),
                Kind::Int => {
                    let _ = write!(out, "{}", v as i64);
                }
                Kind::Flag => out.push(if v > 0.5 { '1' } else { '0' }),
                Kind::Mode => match usize::try_from(v as i64).ok().and_then(|c| labels.get(c)) {
                    Some(l) => out.push_str(l),
                    None => out.push_str("none"),
                },
            }
        }
        out.push('\n');
    }
    out
}

/// Python's `repr` of each value joined by `,` (non-finite as `null`): the float text
/// the MCAP log writes, exposed so tests can compare it with Python's own.
#[pyfunction]
fn py_float_texts(values: PyReadonlyArray1<'_, f64>) -> String {
    let mut out = String::new();
    for (i, v) in values.as_array().iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_py_float(&mut out, *v);
    }
    out
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<McapWriter>()?;
    m.add_function(wrap_pyfunction!(py_float_texts, m)?)?;
    m.add_function(wrap_pyfunction!(csv_rows, m)?)?;
    Ok(())
}
