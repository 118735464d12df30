//! oclab's method plugins. Each sees only the [`oclab_core::Task`] interface: a model behind
//! `dyn DynModel`, its parameters, initial states and data.

pub mod baselines;
pub mod corrections;
pub mod ioc;
pub mod learning;
pub mod pdp;
pub mod planning;
pub mod policies;
pub mod sparse_demos;
mod warm_start;

use oclab_core::Registry;

/// clarabel settings for the small, well-scaled conic problems of the methods (the bounded weight
/// QP, the Chebyshev-centre LP): tolerances at 1e-12, quiet.
pub(crate) fn precise_clarabel_settings() -> Result<clarabel::solver::DefaultSettings<f64>, String>
{
    clarabel::solver::DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .map_err(|e| format!("clarabel settings: {e:?}"))
}

/// Registers every method of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_method(planning::OcSolve::DDP);
    registry.add_method(planning::OcSolve::ILQR);
    registry.add_method(pdp::PdpIoc::PDP);
    registry.add_method(pdp::PdpIoc::DIFF_MPC);
    registry.add_method(pdp::PdpSysId);
    registry.add_method(pdp::PdpControl);
    registry.add_method(baselines::InverseKkt);
    registry.add_method(baselines::PolicyCloning);
    registry.add_method(baselines::Dmdc);
    registry.add_method(baselines::NnSysId);
    registry.add_method(baselines::Gps);
    registry.add_method(baselines::Gail);
    registry.add_method(ioc::IocRecovery::RECOVERY);
    registry.add_method(ioc::IocRecovery::KKT);
    registry.add_method(ioc::IocIncremental);
    registry.add_method(ioc::IocMultiphase::RECOVERY);
    registry.add_method(ioc::IocPredict);
    registry.add_method(ioc::IocMultiphase::KKT_WINDOW);
    registry.add_method(ioc::IocDistributed);
    registry.add_method(corrections::Corrections);
    registry.add_method(corrections::Deformation);
    registry.add_method(sparse_demos::SparseDemos::PMP);
    registry.add_method(sparse_demos::SparseDemos::NUMERICAL);
    registry.add_method(sparse_demos::keyframes::Keyframes);
}
