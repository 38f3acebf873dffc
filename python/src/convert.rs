//! NumPy in: any array-like of numbers is accepted; a C-contiguous `float64` array is read
//! in place (no copy), anything else is converted once.

use std::borrow::Cow;

use numpy::{AllowTypeChange, PyArrayLike1, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::invalid;

/// A flat view of an array-like of `f64` of any shape (row-major).
pub type Floats<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;

/// A 1-D array-like of `f64`.
pub type Floats1<'py> = PyArrayLike1<'py, f64, AllowTypeChange>;

/// The values of `a` in row-major order: borrowed when contiguous, else copied.
pub fn values<'a>(a: &'a Floats<'_>) -> Cow<'a, [f64]> {
    match a.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(a.as_array().iter().copied().collect()),
    }
}

/// The values of `a`, which must hold `rows * cols` numbers laid out as `(rows, cols)` or
/// flat; `field` names the argument in the error.
pub fn matrix<'a>(
    a: &'a Floats<'_>,
    field: &str,
    rows: usize,
    cols: usize,
) -> PyResult<Cow<'a, [f64]>> {
    shaped(a, field, &[rows, cols])
}

/// The values of `a`, of shape `dims` or flat with as many values.
pub fn shaped<'a>(a: &'a Floats<'_>, field: &str, dims: &[usize]) -> PyResult<Cow<'a, [f64]>> {
    let shape = a.shape();
    let len: usize = dims.iter().product();
    if shape != dims && shape != [len] {
        return Err(invalid(
            field,
            format!("expected shape {dims:?} (or {len} values), got {shape:?}"),
        ));
    }
    finite(field, values(a))
}

/// Checks that every value is finite.
pub fn finite<'a>(field: &str, v: Cow<'a, [f64]>) -> PyResult<Cow<'a, [f64]>> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(invalid(
            field,
            format!("non-finite value {} at flat index {i}", v[i]),
        )),
        None => Ok(v),
    }
}

/// A vector of exactly `len` finite numbers.
pub fn vector(a: &Floats1<'_>, field: &str, len: usize) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    if v.len() != len {
        return Err(invalid(
            field,
            format!("expected {len} values, got {}", v.len()),
        ));
    }
    Ok(finite(field, Cow::Owned(v))?.into_owned())
}
