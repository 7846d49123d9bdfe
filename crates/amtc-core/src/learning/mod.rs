//! The learning maths the adaptation shares (SPEC §7): TSK fuzzy neural nets, recursive
//! least squares, and the finite-horizon LQ sweep.

pub mod fnn;
pub mod lq;
mod lq_kernels;
pub mod rls;
