//! Tests of the environments' `urdf_arm` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::arm::urdf_arm::*;
use oclab_envs::ArmClosedForm;
use oclab_oc::Stage;
use oclab_oc::{finite_diff, solve, DdpOptions, Discretization, DynModel, Problem};
use std::f64::consts::FRAC_PI_2;
use std::path::Path;

/// The Appendix A.2 arm equals chapter 2's closed form (spec ch. 2 §8.1, angles from the
/// horizontal): `M = [[a1 + 2a2 c2, a3 + a2 c2], [a3 + a2 c2, a3]]`, the Coriolis terms
/// with a2 and gravity `[b1 g c1 + b2 g c12, b2 g c12]`, a1 = 2.5, a2 = 0.5, a3 = 0.75,
/// b1 = 1.5, b2 = 0.5 — through inverse dynamics at random states.
#[test]
fn the_appendix_a2_arm_has_chapter_2s_equations_of_motion() {
    let arm = UrdfArm::two_link_appendix_a2();
    let mut p = arm.defaults().to_vec();
    let g = 9.8;
    *p.last_mut().unwrap() = g;
    let (a1, a2, a3, b1, b2) = (2.5, 0.5, 0.75, 1.5, 0.5);
    let mut rng = Rng(7);
    for _ in 0..20 {
        let q = [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)];
        let dq = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
        let ddq = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
        let (c2, s2) = (q[1].cos(), q[1].sin());
        let m = [[a1 + 2.0 * a2 * c2, a3 + a2 * c2], [a3 + a2 * c2, a3]];
        let c = [
            [-a2 * dq[1] * s2, -a2 * (dq[0] + dq[1]) * s2],
            [a2 * dq[0] * s2, 0.0],
        ];
        let gravity = [
            b1 * g * q[0].cos() + b2 * g * (q[0] + q[1]).cos(),
            b2 * g * (q[0] + q[1]).cos(),
        ];
        let tau = arm.inverse_dynamics(&q, &dq, &ddq, &p);
        for i in 0..2 {
            let want = m[i][0] * ddq[0]
                + m[i][1] * ddq[1]
                + c[i][0] * dq[0]
                + c[i][1] * dq[1]
                + gravity[i];
            assert!((tau[i] - want).abs() <= 1e-12, "τ{i}: {} vs {want}", tau[i]);
        }
    }
}

/// splitmix64: reproducible random numbers without a dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| self.range(lo, hi)).collect()
    }
}

/// Random physical parameters (and weights) for a k-link arm with gravity `g`.
fn random_params(rng: &mut Rng, k: usize, g: f64) -> Vec<f64> {
    let mut p = Vec::new();
    for _ in 0..k {
        p.push(rng.range(0.4, 2.0));
        p.push(rng.range(0.3, 3.0));
    }
    p.extend(rng.vec(2 * k + 1, 0.1, 2.0));
    p.push(g);
    p
}

/// The bundled two-link arm turned into the world x–z plane: a fixed root joint rolled by
/// π/2 maps the base's z axis to world −y, so with ROS gravity it is the closed form again.
fn vertical_xz_arm() -> UrdfArm {
    let text = include_str!("../../../plugins/envs/arm/assets/two_link_arm.urdf").replace(
        "<link name=\"base_link\"/>",
        r#"<link name="world"/>
  <joint name="mount" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="base_link"/>"#,
    );
    UrdfArm::from_str(&text, "vertical.urdf")
        .unwrap()
        .with_gravity_direction(UrdfArm::GRAVITY_ROS)
}

#[test]
fn urdf_two_link_matches_closed_form() {
    let oracle = ArmClosedForm::new();
    let arms = [
        ("x-y plane", UrdfArm::two_link_default()),
        ("x-z plane", vertical_xz_arm()),
    ];
    let mut rng = Rng(7);
    for (label, arm) in &arms {
        assert_eq!(DynModel::info(arm).params, DynModel::info(&oracle).params);
        assert_eq!(arm.defaults(), ArmClosedForm::DEFAULTS.as_slice());
        let mut worst = 0.0_f64;
        for g in [0.0, 10.0] {
            for _ in 0..6 {
                let p = random_params(&mut rng, 2, g);
                for _ in 0..50 {
                    let mut x = rng.vec(2, -3.2, 3.2);
                    x.extend(rng.vec(2, -3.0, 3.0));
                    let u = rng.vec(2, -5.0, 5.0);
                    let a = DynModel::dynamics(arm, Stage::default(), &x, &u, &p);
                    let b = DynModel::dynamics(&oracle, Stage::default(), &x, &u, &p);
                    for i in 0..4 {
                        worst = worst.max((a[i] - b[i]).abs() / b[i].abs().max(1.0));
                    }
                    let ca = DynModel::stage_cost(arm, Stage::default(), &x, &u, &p);
                    let cb = DynModel::stage_cost(&oracle, Stage::default(), &x, &u, &p);
                    assert!((ca - cb).abs() <= 1e-14 * cb.abs().max(1.0));
                }
            }
        }
        eprintln!("{label}: max |ẋ_urdf − ẋ_closed| / max(1, |ẋ|) = {worst:.2e}");
        assert!(worst <= 1e-12, "{label}: {worst:e}");
    }
}

#[test]
fn urdf_forward_kinematics_is_the_thesis_one() {
    let arm = UrdfArm::two_link_default();
    let mut rng = Rng(11);
    for _ in 0..20 {
        let p = random_params(&mut rng, 2, 10.0);
        let q = rng.vec(2, -3.2, 3.2);
        let points = arm.forward_kinematics(&q, &p);
        let elbow = [p[0] * q[0].cos(), p[0] * q[0].sin(), 0.0];
        let tip = [
            elbow[0] + p[2] * (q[0] + q[1]).cos(),
            elbow[1] + p[2] * (q[0] + q[1]).sin(),
            0.0,
        ];
        let expected = [[0.0; 3], elbow, tip];
        for (got, want) in points.iter().zip(&expected) {
            for c in 0..3 {
                assert!(
                    (got[c] - want[c]).abs() < 1e-14,
                    "{points:?} vs {expected:?}"
                );
            }
        }
        let segments = arm.link_segments(&q, &p);
        assert_eq!(
            segments,
            vec![(points[0], points[1]), (points[1], points[2])]
        );
    }
    let three = UrdfArm::three_link_default();
    assert_eq!(three.defaults()[..6], [1.0, 1.0, 0.8, 0.8, 0.6, 0.5]);
    let straight = three.forward_kinematics(&[0.0; 3], three.defaults());
    assert!((straight[3][0] - 2.4).abs() < 1e-15 && straight[3][1] == 0.0);
}

/// A spatial chain: skewed axes, rotated joint origins, off-diagonal inertia, a static
/// prefix and a fixed tip body merged into the last link.
const SPATIAL: &str = r#"<robot name="spatial">
  <link name="world"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 0.5"/></joint>
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <link name="a"><inertial><origin xyz="0.05 0.02 0.3" rpy="0.1 0.2 0.3"/><mass value="1.2"/>
    <inertia ixx="0.05" ixy="0.004" ixz="-0.003" iyy="0.04" iyz="0.002" izz="0.02"/></inertial></link>
  <joint name="j2" type="continuous"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 0 0.6" rpy="0.4 0 -0.3"/><axis xyz="0 1 0.3"/></joint>
  <link name="b"><inertial><origin xyz="0.25 0.01 0" rpy="0 0.5 0"/><mass value="0.7"/>
    <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.03" iyz="-0.001" izz="0.025"/></inertial></link>
  <joint name="j3" type="continuous"><parent link="b"/><child link="c"/>
    <origin xyz="0.5 0 0" rpy="0 0 0.7"/><axis xyz="1 0.2 0"/></joint>
  <link name="c"><inertial><origin xyz="0.2 0 0.02"/><mass value="0.4"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.005"/></inertial></link>
  <joint name="tool_mount" type="fixed"><parent link="c"/><child link="tool"/>
    <origin xyz="0.4 0 0" rpy="0 0.3 0"/></joint>
  <link name="tool"><inertial><origin xyz="0.02 0 0"/><mass value="0.1"/>
    <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial></link>
</robot>"#;

fn spatial_arm() -> UrdfArm {
    UrdfArm::from_str(SPATIAL, "spatial.urdf")
        .unwrap()
        .with_gravity_direction(UrdfArm::GRAVITY_ROS)
}

/// A planar chain in a skewed plane: its mount turned arbitrarily, joint origins turned about
/// the (parallel) joint axes and offset along them, centres of mass off the plane, full
/// inertia tensors — only the in-plane parts may matter.
const TILTED_PLANAR: &str = r#"<robot name="tilted">
  <link name="world"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 0.5"/></joint>
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.2" rpy="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <link name="a"><inertial><origin xyz="0.3 0.02 0.1" rpy="0.1 0.2 0.3"/><mass value="1.2"/>
    <inertia ixx="0.05" ixy="0.004" ixz="-0.003" iyy="0.04" iyz="0.002" izz="0.02"/></inertial></link>
  <joint name="j2" type="continuous"><parent link="a"/><child link="b"/>
    <origin xyz="0.6 0.1 -0.15" rpy="0 0 -0.3"/><axis xyz="0 0 1"/></joint>
  <link name="b"><inertial><origin xyz="0.25 0.01 0.05" rpy="0 0.5 0"/><mass value="0.7"/>
    <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.03" iyz="-0.001" izz="0.025"/></inertial></link>
  <joint name="j3" type="continuous"><parent link="b"/><child link="c"/>
    <origin xyz="0.5 0 0" rpy="0 0 0.7"/><axis xyz="0 0 1"/></joint>
  <link name="c"><inertial><origin xyz="0.2 0 0.02"/><mass value="0.4"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.005"/></inertial></link>
</robot>"#;

fn tilted_arm() -> UrdfArm {
    UrdfArm::from_str(TILTED_PLANAR, "tilted.urdf").unwrap()
}

/// The planar recursion (2-D, used for every chain with parallel joint axes) against the
/// general 3-D one on the same arms: every bundled arm under both gravity conventions, the
/// two-link arm in the x–z plane, and a planar chain in a skewed plane; the spatial chain is
/// not planar.
#[test]
fn the_planar_recursion_equals_the_spatial_one() {
    assert!(!spatial_arm().is_planar());
    // A reversed axis (j3: 0 0 −1) takes the 3-D recursion: only equal axes count as parallel.
    let last = r#"rpy="0 0 0.7"/><axis xyz="0 0 1"/>"#;
    let reversed = TILTED_PLANAR.replace(last, r#"rpy="0 0 0.7"/><axis xyz="0 0 -1"/>"#);
    assert!(!UrdfArm::from_str(&reversed, "reversed.urdf")
        .unwrap()
        .is_planar());
    let mut arms = vec![("tilted", tilted_arm()), ("x-z plane", vertical_xz_arm())];
    for (name, arm) in [
        ("two-link", UrdfArm::two_link_default()),
        ("appendix A.2", UrdfArm::two_link_appendix_a2()),
        ("three-link", UrdfArm::three_link_default()),
        ("squat human", UrdfArm::squat_human()),
    ] {
        arms.push((
            name,
            arm.clone().with_gravity_direction(UrdfArm::GRAVITY_ROS),
        ));
        arms.push((name, arm));
    }
    let mut rng = Rng(11);
    for (name, arm) in arms {
        assert!(arm.is_planar(), "{name}");
        let spatial = arm.clone().with_spatial_recursion();
        let k = arm.dof();
        let mut worst = 0.0_f64;
        for g in [0.0, 9.81] {
            for _ in 0..20 {
                let p = random_params(&mut rng, k, g);
                let mut x = rng.vec(k, -3.2, 3.2);
                x.extend(rng.vec(k, -3.0, 3.0));
                let u = rng.vec(k, -5.0, 5.0);
                let a = DynModel::dynamics(&arm, Stage::default(), &x, &u, &p);
                let b = DynModel::dynamics(&spatial, Stage::default(), &x, &u, &p);
                for i in 0..2 * k {
                    worst = worst.max((a[i] - b[i]).abs() / b[i].abs().max(1.0));
                }
            }
        }
        assert!(
            worst <= 1e-12,
            "{name}: planar and spatial ẋ differ by {worst:e}"
        );
    }
}

/// Step Jacobians, cost gradients and Hamiltonian Hessian blocks of `arm` against finite
/// differences (`oclab_oc::finite_diff::derivatives`) at four random stages.
fn derivative_check(
    label: &str,
    arm: &UrdfArm,
    p: &[f64],
    disc: Discretization,
    rng: &mut Rng,
) -> f64 {
    let k = arm.dof();
    let mut worst = 0.0_f64;
    for trial in 0..4 {
        let mut x = rng.vec(k, -2.0, 2.0);
        x.extend(rng.vec(k, -1.5, 1.5));
        let u = rng.vec(k, -2.0, 2.0);
        let lam = rng.vec(2 * k, -1.0, 1.0);
        let blocks = finite_diff::derivatives(arm, &disc, Stage::default(), &x, &u, p, &lam);
        for (block, err) in blocks {
            assert!(
                err <= 1e-6,
                "{label} trial {trial} {block}: relative error {err:e}"
            );
            worst = worst.max(err);
        }
    }
    eprintln!("{label}: worst relative derivative error {worst:.2e}");
    worst
}

#[test]
fn urdf_three_link_derivatives_match_finite_differences() {
    let mut rng = Rng(3);
    let three = UrdfArm::three_link_default();
    let spatial = spatial_arm();
    for g in [0.0, 10.0] {
        let mut p = three.defaults().to_vec();
        *p.last_mut().unwrap() = g;
        derivative_check(
            &format!("three-link euler g={g}"),
            &three,
            &p,
            Discretization::euler(0.1),
            &mut rng,
        );
        derivative_check(
            &format!("three-link rk4 g={g}"),
            &three,
            &p,
            Discretization::rk4(0.05),
            &mut rng,
        );
        let p = random_params(&mut rng, 3, g);
        derivative_check(
            &format!("spatial euler g={g}"),
            &spatial,
            &p,
            Discretization::euler(0.1),
            &mut rng,
        );
    }
}

/// Largest relative energy change over 2 s of torque-free RK4 (dt 1e-3).
fn energy_drift(arm: &UrdfArm, p: &[f64], x0: &[f64]) -> (f64, f64) {
    let disc = Discretization::rk4(1e-3);
    let u = vec![0.0; arm.dof()];
    let e0: f64 = arm.energy(x0, p);
    let mut x = x0.to_vec();
    let mut worst = 0.0_f64;
    for _ in 0..2000 {
        x = arm
            .step(&disc, Stage::default(), &x, &u, p)
            .as_slice()
            .to_vec();
        worst = worst.max((arm.energy(&x, p) - e0).abs() / e0.abs());
    }
    (e0, worst)
}

#[test]
fn urdf_energy_is_conserved_without_torque() {
    let three = UrdfArm::three_link_default();
    let x0 = [0.3, -0.7, 1.1, 1.2, -0.8, 1.5];
    let spatial = spatial_arm();
    let mut rng = Rng(5);
    let spatial_p = random_params(&mut rng, 3, 0.0);
    for g in [0.0, 10.0] {
        let mut p = three.defaults().to_vec();
        *p.last_mut().unwrap() = g;
        let (e0, drift) = energy_drift(&three, &p, &x0);
        eprintln!("three-link g={g}: E0 = {e0:.6}, max relative drift {drift:.2e}");
        assert!(drift < 1e-8, "three-link g={g}: drift {drift:e}");
        let mut p = spatial_p.clone();
        *p.last_mut().unwrap() = g;
        let (e0, drift) = energy_drift(&spatial, &p, &x0);
        eprintln!("spatial g={g}: E0 = {e0:.6}, max relative drift {drift:.2e}");
        assert!(drift < 1e-8, "spatial g={g}: drift {drift:e}");
    }
    // With gravity the potential must be what the dynamics feel: at rest, q̈ = −M⁻¹ ∂V/∂q.
    let mut p = three.defaults().to_vec();
    *p.last_mut().unwrap() = 10.0;
    let q = [0.4, -0.9, 0.6];
    let m = three.mass_matrix(&q, &p);
    let mut rest = q.to_vec();
    rest.extend([0.0; 3]);
    let acc = DynModel::dynamics(&three, Stage::default(), &rest, &[0.0; 3], &p);
    for i in 0..3 {
        let mut plus = rest.clone();
        let mut minus = rest.clone();
        plus[i] += 1e-6;
        minus[i] -= 1e-6;
        let dv = (three.energy(&plus, &p) - three.energy(&minus, &p)) / 2e-6;
        let force: f64 = (0..3).map(|j| m[i * 3 + j] * acc[3 + j]).sum();
        assert!(
            (force + dv).abs() < 1e-7,
            "joint {i}: M q̈ = {force}, −∂V/∂q = {}",
            -dv
        );
    }
}

#[test]
fn urdf_mass_matrix_is_symmetric_and_matches_inverse_dynamics() {
    // The spatial chain (3-D recursion), and planar ones (the composite-rigid-body mass matrix
    // against the 2-D recursion's unit-acceleration columns).
    let arms = [spatial_arm(), UrdfArm::three_link_default(), tilted_arm()];
    let mut rng = Rng(9);
    for arm in &arms {
        let p = random_params(&mut rng, 3, 10.0);
        let (q, dq, ddq) = (
            rng.vec(3, -2.0, 2.0),
            rng.vec(3, -1.0, 1.0),
            rng.vec(3, -1.0, 1.0),
        );
        let m = arm.mass_matrix(&q, &p);
        let bias = arm.inverse_dynamics(&q, &[0.0; 3], &[0.0; 3], &p);
        for j in 0..3 {
            let mut unit = [0.0; 3];
            unit[j] = 1.0;
            let column = arm.inverse_dynamics(&q, &[0.0; 3], &unit, &p);
            for i in 0..3 {
                assert!((m[i * 3 + j] - m[j * 3 + i]).abs() < 1e-14);
                let want = column[i] - bias[i];
                assert!(
                    (m[i * 3 + j] - want).abs() < 1e-12 * want.abs().max(1.0),
                    "{}: M[{i}][{j}] = {} against inverse dynamics {want}",
                    arm.robot_name(),
                    m[i * 3 + j]
                );
            }
        }
        let tau = arm.inverse_dynamics(&q, &dq, &ddq, &p);
        let mut x = q.clone();
        x.extend(&dq);
        let dx = DynModel::dynamics(arm, Stage::default(), &x, &tau, &p);
        for i in 0..3 {
            assert!(
                (dx[3 + i] - ddq[i]).abs() < 1e-12,
                "{}: forward ∘ inverse dynamics",
                arm.robot_name()
            );
        }
    }
}

#[test]
fn urdf_tip_body_is_merged_into_the_last_link() {
    // A 0.5 kg point payload at the tip of link 2 versus the same composite written out by
    // hand: mass 1.5, centre of mass 2/3, izz = 1/12 + (1/6)² + 0.5 (1/3)² = 1/6.
    let base = include_str!("../../../plugins/envs/arm/assets/two_link_arm.urdf");
    let payload = base.replace(
        "</robot>",
        r#"<joint name="payload_mount" type="fixed"><parent link="link2"/><child link="payload"/>
    <origin xyz="1 0 0"/></joint>
  <link name="payload"><inertial><mass value="0.5"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
</robot>"#,
    );
    let merged = UrdfArm::from_str(&payload, "payload.urdf").unwrap();
    let link2 = base.rfind("<inertial>").unwrap();
    let end = base.rfind("</inertial>").unwrap();
    let by_hand = format!(
        "{}<inertial><origin xyz=\"{} 0 0\"/><mass value=\"1.5\"/><inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" \
             iyy=\"{}\" iyz=\"0\" izz=\"{}\"/>{}",
        &base[..link2],
        2.0 / 3.0,
        1.0 / 6.0,
        1.0 / 6.0,
        &base[end..]
    );
    let by_hand = UrdfArm::from_str(&by_hand, "by_hand.urdf").unwrap();
    assert!((merged.defaults()[3] - 1.5).abs() < 1e-15 && merged.defaults()[2] == 1.0);
    let mut rng = Rng(13);
    for _ in 0..10 {
        let p = random_params(&mut rng, 2, 10.0);
        let x = rng.vec(4, -2.0, 2.0);
        let u = rng.vec(2, -2.0, 2.0);
        let a = DynModel::dynamics(&merged, Stage::default(), &x, &u, &p);
        let b = DynModel::dynamics(&by_hand, Stage::default(), &x, &u, &p);
        assert!((&a - &b).amax() < 1e-12, "{a} vs {b}");
    }
}

#[test]
fn urdf_ddp_reaches_with_three_links() {
    let arm = UrdfArm::three_link_default();
    let x0 = vec![-FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0];
    let problem = Problem::new(
        &arm,
        Discretization::euler(0.1),
        arm.defaults().to_vec(),
        x0,
        30,
    )
    .unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    let end = sol.traj.x.last().unwrap();
    eprintln!(
        "three-link DDP: cost {:.6}, {} iterations, residual {:.2e}, x_T = {:?}",
        sol.cost,
        sol.iterations,
        sol.pmp_residual,
        end.as_slice()
    );
    assert!(sol.pmp_residual <= 1e-9);
    assert!(
        (end[0] - FRAC_PI_2).abs() < 0.2,
        "the arm should end near straight up"
    );
}

#[test]
fn urdf_ddp_two_link_equals_closed_form_optimum() {
    let x0 = vec![-FRAC_PI_2, 0.0, 0.0, 0.0];
    let p = ArmClosedForm::DEFAULTS.to_vec();
    let urdf = UrdfArm::two_link_default();
    let oracle = ArmClosedForm::new();
    let cost = |m: &dyn DynModel| {
        let problem =
            Problem::new(m, Discretization::euler(0.1), p.clone(), x0.clone(), 35).unwrap();
        let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
        assert!(sol.pmp_residual <= 1e-9);
        sol.cost
    };
    let (a, b) = (cost(&urdf), cost(&oracle));
    eprintln!("two-link DDP optimum: URDF {a:.10}, closed form {b:.10}");
    assert!((a - b).abs() <= 1e-9 * b);
}

// --- errors ---

/// The bundled two-link arm with pieces replaced, loaded under the name `bad.urdf`.
fn load_modified(edits: &[(&str, &str)]) -> UrdfArmError {
    let mut text = include_str!("../../../plugins/envs/arm/assets/two_link_arm.urdf").to_string();
    for (from, to) in edits {
        assert!(text.contains(from), "test edit `{from}` does not apply");
        text = text.replacen(from, to, 1);
    }
    let err = UrdfArm::from_str(&text, "bad.urdf").unwrap_err();
    eprintln!("{err}");
    assert!(err.to_string().starts_with("bad.urdf: "), "{err}");
    err
}

const ELBOW: &str = r#"<joint name="elbow" type="continuous">"#;
const LINK2_MASS: &str = r#"<mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.04" length="1"/>
      </geometry>
    </visual>
  </link>
</robot>"#;

#[test]
fn urdf_error_malformed_xml() {
    let err = UrdfArm::from_str("<robot name=\"r\"><link name=\"a\">", "broken.urdf").unwrap_err();
    let msg = err.to_string();
    eprintln!("{msg}");
    assert!(matches!(err, UrdfArmError::Parse { .. }));
    assert!(
        msg.starts_with("broken.urdf: the URDF does not parse"),
        "{msg}"
    );
}

#[test]
fn urdf_error_unreadable_file() {
    let err = UrdfArm::from_file(Path::new("/nonexistent/arm.urdf")).unwrap_err();
    assert!(matches!(err, UrdfArmError::Io { .. }));
    assert!(
        err.to_string()
            .starts_with("/nonexistent/arm.urdf: cannot read"),
        "{err}"
    );
    let ok = UrdfArm::from_file(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../plugins/envs/arm/assets/three_link_arm.urdf"
    )));
    assert_eq!(ok.unwrap().joint_names(), ["shoulder", "elbow", "wrist"]);
}

#[test]
fn urdf_error_branching_tree() {
    let err = load_modified(&[(
        "</robot>",
        r#"<joint name="camera_mount" type="fixed"><parent link="link1"/><child link="camera"/></joint>
  <link name="camera"/>
</robot>"#,
    )]);
    assert!(matches!(err, UrdfArmError::NotSerialChain { .. }));
    assert!(
        err.to_string()
            .contains("<link name=\"link1\"> branches into joints `elbow`, `camera_mount`"),
        "{err}"
    );
}

#[test]
fn urdf_error_prismatic_joint() {
    let err = load_modified(&[(ELBOW, r#"<joint name="elbow" type="prismatic">"#)]);
    assert!(matches!(err, UrdfArmError::UnsupportedJoint { .. }));
    assert!(
        err.to_string()
            .contains("<joint name=\"elbow\" type=\"prismatic\">"),
        "{err}"
    );
}

#[test]
fn urdf_error_fixed_joint_inside_the_chain() {
    let text = include_str!("../../../plugins/envs/arm/assets/three_link_arm.urdf")
        .replace(ELBOW, r#"<joint name="elbow" type="fixed">"#);
    let err = UrdfArm::from_str(&text, "bad.urdf").unwrap_err();
    eprintln!("{err}");
    assert!(
        err.to_string()
            .contains("bad.urdf: <joint name=\"elbow\" type=\"fixed\">"),
        "{err}"
    );
    // At the root a fixed joint is fine (see `vertical_xz_arm`), and so is one after the
    // last revolute joint: there the two-link file becomes one link carrying the second.
    assert_eq!(vertical_xz_arm().dof(), 2);
    let text = include_str!("../../../plugins/envs/arm/assets/two_link_arm.urdf")
        .replace(ELBOW, r#"<joint name="elbow" type="fixed">"#);
    let one = UrdfArm::from_str(&text, "one.urdf").unwrap();
    assert_eq!(
        (one.dof(), one.defaults()[..2].to_vec()),
        (1, vec![1.0, 2.0])
    );
}

#[test]
fn urdf_error_missing_inertial() {
    let link2 = include_str!("../../../plugins/envs/arm/assets/two_link_arm.urdf")
        .rfind("<link name=\"link2\">")
        .unwrap();
    let rest = &include_str!("../../../plugins/envs/arm/assets/two_link_arm.urdf")[link2..];
    let err = load_modified(&[(rest, "<link name=\"link2\"/>\n</robot>")]);
    assert!(matches!(err, UrdfArmError::MissingInertial { .. }));
    assert!(
        err.to_string()
            .contains("<link name=\"link2\"> has no <inertial> element"),
        "{err}"
    );
}

#[test]
fn urdf_error_negative_mass() {
    let err = load_modified(&[(
        LINK2_MASS,
        &LINK2_MASS.replace("<mass value=\"1\"/>", "<mass value=\"-1\"/>"),
    )]);
    assert!(matches!(err, UrdfArmError::BadMass { .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("<link name=\"link2\">: <inertial><mass value> must be positive, got -1"),
        "{msg}"
    );
    let zero = load_modified(&[(
        LINK2_MASS,
        &LINK2_MASS.replace("<mass value=\"1\"/>", "<mass value=\"0\"/>"),
    )]);
    assert!(
        zero.to_string()
            .contains("<mass value> must be positive, got 0"),
        "{zero}"
    );
}

#[test]
fn urdf_error_zero_length() {
    let err = load_modified(&[(
        r#"<origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>"#,
        r#"<origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>"#,
    )]);
    assert!(matches!(err, UrdfArmError::BadLength { .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("<link name=\"link1\">: its length (distance to joint `elbow`"),
        "{msg}"
    );
    assert!(msg.ends_with("must be positive, got 0"), "{msg}");
    // The last link's length from its geometry.
    let err = load_modified(&[(
        LINK2_MASS,
        &LINK2_MASS.replace("length=\"1\"", "length=\"-1\""),
    )]);
    assert!(err.to_string().contains("<link name=\"link2\">: its length (<visual><geometry><cylinder length>) must be positive, got -1"), "{err}");
}

#[test]
fn urdf_error_other_chain_defects() {
    let err = load_modified(&[("<parent link=\"link1\"/>", "<parent link=\"link9\"/>")]);
    assert!(
        err.to_string()
            .contains("<joint name=\"elbow\"> names <parent link=\"link9\">"),
        "{err}"
    );
    let err = load_modified(&[(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#)]);
    assert!(
        err.to_string()
            .contains("<joint name=\"shoulder\"><axis xyz>: must be a non-zero vector"),
        "{err}"
    );
    let err = load_modified(&[("</robot>", "<link name=\"stray\"/>\n</robot>")]);
    assert!(
        err.to_string()
            .contains("links `base_link`, `stray` have no parent joint"),
        "{err}"
    );
}
