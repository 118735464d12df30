//! The dynamics of a planar chain — every joint axis parallel in the world, as in every bundled
//! arm — in two dimensions.
//!
//! About a fixed axis the angular velocities and accelerations are scalars, rotations are 2-D,
//! and only the in-plane parts of the geometry, the inertia about the axis and the in-plane
//! part of gravity produce joint torques. The recursive Newton–Euler algorithm then costs about
//! a third of the 3-D one ([`super::urdf_arm`]), which matters because the engine runs it in
//! dual numbers for every derivative pass.

use crate::urdf_arm::{add, cross, dot, mat_t_vec, mat_vec, norm, scale, Joints};
use oclab_oc::Scalar;

/// How far (per component) a joint axis may be from parallel to its parent's and still count
/// as planar.
const PARALLEL: f64 = 1e-12;

/// One moving link in its plane coordinates: the basis `(e1, e2)` of each link frame is chosen
/// so that the joint rotation is the plain 2-D rotation by `q`.
#[derive(Clone, Debug)]
struct PlanarLink {
    /// Joint origin in the parent's plane coordinates, unscaled.
    pos: [f64; 2],
    /// Centre of mass in this link's plane coordinates, unscaled.
    com: [f64; 2],
    /// Inertia about the joint axis through the centre of mass, unscaled.
    inertia: f64,
}

/// A planar chain's data in plane coordinates (see [`PlanarChain::of`]).
#[derive(Clone, Debug)]
pub(crate) struct PlanarChain {
    links: Vec<PlanarLink>,
    /// The base's plane basis in world coordinates (gravity is projected on it).
    base: [[f64; 3]; 2],
}

/// What [`PlanarChain::of`] reads of a moving link (all in the link's own frame, except
/// `origin_*`, which place it in its parent).
pub(crate) struct LinkFrame<'a> {
    pub origin_xyz: &'a [f64; 3],
    pub origin_rot: &'a [[f64; 3]; 3],
    pub axis: &'a [f64; 3],
    pub com: &'a [f64; 3],
    pub inertia: &'a [[f64; 3]; 3],
}

/// Link quantities at parameters θ, in plane coordinates.
pub(crate) struct ScaledLink<D> {
    pub pos: [D; 2],
    pub com: [D; 2],
    pub inertia: D,
    pub mass: D,
    /// cos q, sin q of the joint.
    pub cs: (D, D),
}

impl PlanarChain {
    /// The chain in plane coordinates, or `None` when some joint axis is not parallel to its
    /// parent's (`origin_rot · axis ≠ parent axis`): then the motion is not planar.
    pub(crate) fn of(links: &[LinkFrame<'_>]) -> Option<PlanarChain> {
        let first = links.first()?;
        for pair in links.windows(2) {
            let turned = mat_vec(pair[1].origin_rot, *pair[1].axis);
            if (0..3).any(|i| (turned[i] - pair[0].axis[i]).abs() > PARALLEL) {
                return None;
            }
        }
        // The base basis: the world axis least aligned with the joint axis, made orthogonal.
        let axis = mat_vec(first.origin_rot, *first.axis);
        let seed = (0..3)
            .min_by(|&i, &j| axis[i].abs().total_cmp(&axis[j].abs()))
            .map(|i| std::array::from_fn(|j| if i == j { 1.0 } else { 0.0 }))
            .unwrap_or([1.0, 0.0, 0.0]);
        let e1 = add(seed, scale(axis, -dot(seed, axis)));
        let e1 = scale(e1, 1.0 / norm(e1));
        let base = [e1, cross(axis, e1)];
        // Each link's e1 is its parent's e1 seen from the link (origin_rot maps link → parent);
        // its e2 is axis × e1, so that rotating by q about the axis is the 2-D rotation.
        let mut parent = base;
        let mut out = Vec::with_capacity(links.len());
        for link in links {
            let e1 = mat_t_vec(link.origin_rot, parent[0]);
            let e2 = cross(*link.axis, e1);
            let plane =
                |v: &[f64; 3], basis: &[[f64; 3]; 2]| [dot(*v, basis[0]), dot(*v, basis[1])];
            out.push(PlanarLink {
                pos: plane(link.origin_xyz, &parent),
                com: plane(link.com, &[e1, e2]),
                inertia: dot(*link.axis, mat_vec(link.inertia, *link.axis)),
            });
            parent = [e1, e2];
        }
        Some(PlanarChain { links: out, base })
    }

    /// The in-plane part of a world vector (gravity), in base plane coordinates.
    pub(crate) fn in_plane(&self, v: [f64; 3]) -> [f64; 2] {
        [dot(v, self.base[0]), dot(v, self.base[1])]
    }

    /// Link `i` at position scale `parent_scale` of its joint origin, length scale `s`, inertia
    /// factor `factor` and mass `mass`, joint angle `q`.
    pub(crate) fn scaled<D: Scalar>(
        &self,
        i: usize,
        parent_scale: D,
        s: D,
        factor: D,
        mass: D,
        q: D,
    ) -> ScaledLink<D> {
        let link = &self.links[i];
        ScaledLink {
            pos: link.pos.map(|v| parent_scale * v),
            com: link.com.map(|v| s * v),
            inertia: factor * link.inertia,
            mass,
            cs: {
                let (sin, cos) = q.sin_cos();
                (cos, sin)
            },
        }
    }
}

/// Recursive Newton–Euler in the plane: the joint torques `tau` for velocities `dq` and
/// accelerations `ddq` (`None`: zero, their terms skipped) under the in-plane gravity
/// acceleration `gravity`. (Results go to slices, not return values: a dual number of many
/// directions is large, and the engine calls this in every derivative pass.)
pub(crate) fn rnea<D: Scalar>(
    links: &[ScaledLink<D>],
    dq: Option<&[D]>,
    ddq: Option<&[D]>,
    gravity: [D; 2],
    tau: &mut [D],
) {
    let zero = D::from(0.0);
    // Per link: the force on it at its centre of mass (link coordinates), its moment about it.
    let mut force: Joints<[D; 2]> = Joints::new();
    let mut moment: Joints<D> = Joints::new();
    // Motion of the current frame: angular velocity and acceleration, origin acceleration
    // (gravity enters as an upward base acceleration).
    let (mut w, mut dw) = (zero, zero);
    let mut a = gravity.map(|v| -v);
    for (i, link) in links.iter().enumerate() {
        // The joint origin's acceleration in the parent frame, then in this link's.
        let p = link.pos;
        let mut ao = [a[0] - dw * p[1], a[1] + dw * p[0]];
        if dq.is_some() {
            let w2 = w * w;
            ao = [ao[0] - w2 * p[0], ao[1] - w2 * p[1]];
        }
        let (c, s) = link.cs;
        a = [c * ao[0] + s * ao[1], c * ao[1] - s * ao[0]];
        if let Some(dq) = dq {
            w += dq[i];
        }
        if let Some(ddq) = ddq {
            dw += ddq[i];
        }
        let r = link.com;
        let mut ac = [a[0] - dw * r[1], a[1] + dw * r[0]];
        if dq.is_some() {
            let w2 = w * w;
            ac = [ac[0] - w2 * r[0], ac[1] - w2 * r[1]];
        }
        force.push([link.mass * ac[0], link.mass * ac[1]]);
        moment.push(link.inertia * dw);
    }
    // Backward: the force and moment (about the joint) each link passes to its parent.
    let k = links.len();
    let (mut f, mut n) = ([zero; 2], zero);
    for i in (0..k).rev() {
        // The child's force in this link's coordinates, and its moment about this joint.
        let mut f_child = [zero; 2];
        let mut n_child = zero;
        if i + 1 < k {
            let (c, s) = links[i + 1].cs;
            f_child = [c * f[0] - s * f[1], s * f[0] + c * f[1]];
            let p = links[i + 1].pos;
            n_child = n + p[0] * f_child[1] - p[1] * f_child[0];
        }
        let r = links[i].com;
        let fi = force[i];
        n = moment[i] + n_child + r[0] * fi[1] - r[1] * fi[0];
        f = [fi[0] + f_child[0], fi[1] + f_child[1]];
        tau[i] = n;
    }
}

/// The mass matrix `M(q)` (row-major k×k, into `m`) from the kinetic energy: with `P_i` the
/// joint points and `C_l` the centres of mass in the base plane,
/// `M_ij = Σ_{l ≥ max(i, j)} I_l + m_l (C_l − P_i)·(C_l − P_j)`, summed from the tip as
/// composite masses, first and second moments (the composite-rigid-body algorithm in the plane).
pub(crate) fn mass_matrix<D: Scalar>(links: &[ScaledLink<D>], m: &mut [D]) {
    let k = links.len();
    let (zero, one) = (D::from(0.0), D::from(1.0));
    let rotate = |(c, s): (D, D), v: [D; 2]| [c * v[0] - s * v[1], s * v[0] + c * v[1]];
    let dot = |a: [D; 2], b: [D; 2]| a[0] * b[0] + a[1] * b[1];
    // Joint points and centres of mass, the first joint at the origin (M does not depend on
    // where the base is).
    let mut joints: Joints<[D; 2]> = Joints::new();
    let mut coms: Joints<[D; 2]> = Joints::new();
    let (mut frame, mut point) = ((one, zero), [zero; 2]);
    for (i, link) in links.iter().enumerate() {
        if i > 0 {
            let step = rotate(frame, link.pos);
            point = [point[0] + step[0], point[1] + step[1]];
        }
        let (c, s) = link.cs;
        frame = (frame.0 * c - frame.1 * s, frame.1 * c + frame.0 * s);
        let r = rotate(frame, link.com);
        joints.push(point);
        coms.push([point[0] + r[0], point[1] + r[1]]);
    }
    let (mut mass, mut first, mut second) = (zero, [zero; 2], zero);
    for j in (0..k).rev() {
        let (link, c) = (&links[j], coms[j]);
        mass += link.mass;
        first = [first[0] + link.mass * c[0], first[1] + link.mass * c[1]];
        second += link.inertia + link.mass * dot(c, c);
        for i in 0..=j {
            let (pi, pj) = (joints[i], joints[j]);
            let v = second - dot([pi[0] + pj[0], pi[1] + pj[1]], first) + mass * dot(pi, pj);
            m[i * k + j] = v;
            m[j * k + i] = v;
        }
    }
}
