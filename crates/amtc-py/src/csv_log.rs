//! `amtc._core.csv_read_log`: the numbers and mode labels of a flight log's CSV, read in
//! one native pass (the report's reading of `log.csv`: ≈ 25 ms for the paper flight's
//! 8 860 rows against ≈ 0.2 s for `float()` on every cell in Python).
//!
//! Fields are split as the `csv` module's default dialect splits them (`"` quotes, `""`
//! inside quotes, a quoted field may hold `,` and line ends; `\n` or `\r\n` ends a row);
//! numbers are read with Rust's `f64` parser, correctly rounded like Python's `float()`,
//! so the values are the same bits. Anything it does not take (a row of another width,
//! a cell Rust's parser refuses) is a `ValueError`: `amtc.flight.metrics.read_log_csv`
//! then reads the file the Python way, which accepts exactly what it always did and
//! gives its own error.

use std::fs::File;
use std::io::{BufRead, BufReader};

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

/// Reads the records of a CSV file one at a time (fields of the last record in `fields`).
struct Records<R: BufRead> {
    r: R,
    line: Vec<u8>,
    /// The current record's fields (unquoted bytes).
    fields: Vec<Vec<u8>>,
}

impl<R: BufRead> Records<R> {
    /// The next record into `fields`; false at the end of the file.
    fn next(&mut self) -> std::io::Result<bool> {
        let mut n = 0usize;
        let mut in_quotes = false;
        let mut started = false;
        // A field's opening quote counts only at its start (the csv module's default dialect).
        let mut at_start = true;
        let mut cur: Vec<u8> = Vec::new();
        loop {
            self.line.clear();
            if self.r.read_until(b'\n', &mut self.line)? == 0 {
                if !started {
                    return Ok(false);
                }
                break;
            }
            started = true;
            let mut i = 0;
            let line = &self.line;
            let mut ended = false;
            while i < line.len() {
                let c = line[i];
                if in_quotes {
                    if c == b'"' {
                        if line.get(i + 1) == Some(&b'"') {
                            cur.push(b'"');
                            i += 1;
                        } else {
                            in_quotes = false;
                        }
                    } else {
                        cur.push(c);
                    }
                } else {
                    match c {
                        b'"' if at_start => {
                            in_quotes = true;
                            at_start = false;
                        }
                        b',' => {
                            Self::put(&mut self.fields, n, &mut cur);
                            n += 1;
                            at_start = true;
                        }
                        b'\r' if line.get(i + 1) == Some(&b'\n') => {}
                        b'\n' => {
                            ended = true;
                            break;
                        }
                        _ => {
                            cur.push(c);
                            at_start = false;
                        }
                    }
                }
                i += 1;
            }
            if ended || !in_quotes {
                break;
            }
        }
        Self::put(&mut self.fields, n, &mut cur);
        self.fields.truncate(n + 1);
        Ok(true)
    }

    fn put(fields: &mut Vec<Vec<u8>>, n: usize, cur: &mut Vec<u8>) {
        if fields.len() <= n {
            fields.push(Vec::new());
        }
        std::mem::swap(&mut fields[n], cur);
        cur.clear();
    }
}

/// The rows of the log CSV `path` after its header, every `stride`-th one and the last:
/// an (n, width − 1) array of the numeric columns (all but `mode_col`, in order) and the
/// mode labels. A row that is not `width` fields, or a number Rust does not parse, is a
/// `ValueError` naming the row.
#[pyfunction]
#[pyo3(signature = (path, width, mode_col, stride))]
pub fn csv_read_log<'py>(
    py: Python<'py>,
    path: &str,
    width: usize,
    mode_col: usize,
    stride: usize,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Vec<String>)> {
    if mode_col >= width || stride == 0 {
        return Err(PyValueError::new_err(format!(
            "CSV log: mode column {mode_col} of {width}, stride {stride}"
        )));
    }
    let read = py.detach(|| -> Result<(Vec<f64>, Vec<String>), String> {
        let io = |e: std::io::Error| format!("\u{0}{path}: {e}");
        let f = File::open(path).map_err(io)?;
        let mut rec = Records {
            r: BufReader::with_capacity(1 << 16, f),
            line: Vec::new(),
            fields: Vec::new(),
        };
        if !rec.next().map_err(io)? {
            return Ok((Vec::new(), Vec::new()));
        }
        let mut nums: Vec<f64> = Vec::new();
        let mut modes: Vec<String> = Vec::new();
        let mut last: Option<Vec<Vec<u8>>> = None;
        let mut i = 0usize;
        let mut kept_last = false;
        let keep = |fields: &[Vec<u8>], nums: &mut Vec<f64>, modes: &mut Vec<String>, i: usize| {
            if fields.len() != width {
                return Err(format!("row {i}: {} fields, not {width}", fields.len()));
            }
            for (j, cell) in fields.iter().enumerate() {
                if j == mode_col {
                    let label = std::str::from_utf8(cell)
                        .map_err(|_| format!("row {i}: column {j} is not UTF-8"))?;
                    modes.push(label.to_owned());
                } else {
                    let v = std::str::from_utf8(cell)
                        .ok()
                        .and_then(|s| s.parse::<f64>().ok())
                        .ok_or_else(|| format!("row {i}: column {j} does not parse"))?;
                    nums.push(v);
                }
            }
            Ok(())
        };
        while rec.next().map_err(io)? {
            kept_last = i.is_multiple_of(stride);
            if kept_last {
                keep(&rec.fields, &mut nums, &mut modes, i)?;
                last = None;
            } else {
                match last.as_mut() {
                    Some(l) => l.clone_from(&rec.fields),
                    None => last = Some(rec.fields.clone()),
                }
            }
            i += 1;
        }
        if !kept_last {
            if let Some(l) = last {
                keep(&l, &mut nums, &mut modes, i - 1)?;
            }
        }
        Ok((nums, modes))
    });
    let (nums, modes) = read.map_err(|e| match e.strip_prefix('\u{0}') {
        Some(io) => PyOSError::new_err(io.to_string()),
        None => PyValueError::new_err(format!("CSV log: {e}")),
    })?;
    let n = modes.len();
    let a = PyArray1::from_vec(py, nums);
    Ok((a.reshape([n, width - 1])?, modes))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(csv_read_log, m)?)?;
    Ok(())
}
