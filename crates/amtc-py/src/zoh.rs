//! `amtc._core.zoh_discretize`: the zero-order-hold `(Φ, Γ)` of a continuous `(A, B)`
//! with nalgebra's matrix exponential (scaling and squaring with Padé approximants), for
//! the load-time check of a design (`amtc.design.file.check_design`): flying a cached
//! design then needs no scipy. Design-time work keeps scipy's `expm`
//! (`amtc.design.discretize`), whose bits the golden flights depend on.

use nalgebra::DMatrix;
use numpy::{PyArray2, PyReadonlyArray2, ToPyArray};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

type Pair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// `(Φ, Γ)` = the blocks of `exp([[A, B], [0, 0]]·dt)`: A n×n, B n×m, dt > 0.
#[pyfunction]
fn zoh_discretize<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    dt: f64,
) -> PyResult<Pair<'py>> {
    let (a, b) = (a.as_array(), b.as_array());
    let (n, n2) = a.dim();
    let (nb, m) = b.dim();
    if n != n2 || nb != n || !(dt > 0.0 && dt.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "zoh_discretize: A {n}×{n2}, B {nb}×{m}, dt = {dt}: A must be square, B have A's rows, dt be positive"
        )));
    }
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(
            "zoh_discretize: A and B must be finite",
        ));
    }
    let k = n + m;
    let em = DMatrix::from_fn(k, k, |i, j| {
        if i >= n {
            0.0
        } else if j < n {
            a[(i, j)] * dt
        } else {
            b[(i, j - n)] * dt
        }
    });
    let e = em.exp();
    let phi = numpy::ndarray::Array2::from_shape_fn((n, n), |(i, j)| e[(i, j)]);
    let gamma = numpy::ndarray::Array2::from_shape_fn((n, m), |(i, j)| e[(i, n + j)]);
    Ok((phi.to_pyarray(py), gamma.to_pyarray(py)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(zoh_discretize, m)?)?;
    Ok(())
}
