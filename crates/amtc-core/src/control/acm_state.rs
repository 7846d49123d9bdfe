//! The mutable state of an [`ActiveControlModel`]: its RLS (θ = the consequents, P, λ,
//! counters); the premises and normalisation are the design's.

use super::*;
use crate::learning::fnn::FnnRlsState;

impl ActiveControlModel {
    /// Put back the RLS state ([`crate::learning::fnn::FnnRls::save_state`] of
    /// [`ActiveControlModel::rls`]) of an ACM of the same size: consequents, covariance,
    /// λ and counters.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `snapshot`, field `what`) for another size or a
    /// non-finite value; the ACM is then unchanged.
    pub fn load_rls_state(&mut self, s: &FnnRlsState, what: &str) -> Result<()> {
        self.rls.load_state(&mut self.fnn, s, what)
    }
}
