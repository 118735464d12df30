//! Finite-difference references for a model's exact derivatives: what every environment's
//! tests (and a plugin author's) check [`DynModel`]'s Jacobians and Hessians against.

use crate::{Discretization, DynModel, Stage};

/// Richardson-extrapolated central difference: `(4 D(h/2) − D(h)) / 3` cancels the `h²`
/// error term, so a large `h` (little round-off) still gives ~1e-10 accuracy.
pub fn richardson(d: impl Fn(f64) -> f64, h: f64) -> f64 {
    (4.0 * d(h / 2.0) - d(h)) / 3.0
}

/// `∂f_i/∂z_j` by central differences; rows are outputs.
pub fn jacobian(f: &dyn Fn(&[f64]) -> Vec<f64>, z: &[f64], h: f64) -> Vec<Vec<f64>> {
    let nout = f(z).len();
    let mut out = vec![vec![0.0; z.len()]; nout];
    for j in 0..z.len() {
        let at = |s: f64| {
            let mut zz = z.to_vec();
            zz[j] += s;
            f(&zz)
        };
        for (i, row) in out.iter_mut().enumerate() {
            row[j] = richardson(|h| (at(h)[i] - at(-h)[i]) / (2.0 * h), h);
        }
    }
    out
}

/// Rows `0..rows` of the Hessian `∂²f/∂z_i∂z_j` (every column) by the four-point central
/// formula: the blocks a model's derivatives are checked on (`∂²H/∂z²`, `∂²H/∂z∂θ`) without
/// the `∂²H/∂θ²` block, which a network's many parameters would make quadratic in their count.
// Indices, not iterators: each entry is also written mirrored, `out[j][i]`.
#[allow(clippy::needless_range_loop)]
pub fn hessian(f: &dyn Fn(&[f64]) -> f64, z: &[f64], rows: usize, h: f64) -> Vec<Vec<f64>> {
    let at = |i: usize, si: f64, j: usize, sj: f64| {
        let mut zz = z.to_vec();
        zz[i] += si;
        zz[j] += sj;
        f(&zz)
    };
    let entry = |i: usize, j: usize| {
        let d = |h: f64| {
            (at(i, h, j, h) - at(i, h, j, -h) - at(i, -h, j, h) + at(i, -h, j, -h)) / (4.0 * h * h)
        };
        richardson(d, h)
    };
    // Pairs within the leading block once (its lower triangle), then mirrored.
    let mut out = vec![vec![0.0; z.len()]; rows];
    for i in 0..rows {
        for j in 0..=i {
            let v = entry(i, j);
            out[i][j] = v;
            out[j][i] = v;
        }
        for j in rows..z.len() {
            out[i][j] = entry(i, j);
        }
    }
    out
}

/// Worst entrywise error `|a(i, j) − b[rows_i][cols_j]| / max(1, |b|)` of an engine block
/// `a` against the matching block of a finite-difference matrix `b`.
pub fn rel_err(
    a: &dyn Fn(usize, usize) -> f64,
    b: &[Vec<f64>],
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
) -> f64 {
    let mut worst = 0.0_f64;
    for (i, bi) in rows.enumerate() {
        for (j, bj) in cols.clone().enumerate() {
            worst = worst.max((a(i, j) - b[bi][bj]).abs() / b[bi][bj].abs().max(1.0));
        }
    }
    worst
}

/// Checks `stage_jacobian`, `stage_derivs` (at stage `s`, with costate `lam`) and
/// `final_derivs` of `model` against finite differences, for every parameter; returns the worst
/// relative error of each block, named.
#[allow(clippy::too_many_arguments)]
pub fn derivatives(
    model: &dyn DynModel,
    disc: &Discretization,
    s: Stage,
    x: &[f64],
    u: &[f64],
    p: &[f64],
    lam: &[f64],
) -> Vec<(&'static str, f64)> {
    let (n, m, r) = (x.len(), u.len(), p.len());
    let wrt: Vec<usize> = (0..r).collect();
    let z: Vec<f64> = x.iter().chain(u).chain(p).copied().collect();
    let split = |z: &[f64]| (z[..n].to_vec(), z[n..n + m].to_vec(), z[n + m..].to_vec());
    let step = |z: &[f64]| {
        let (x, u, p) = split(z);
        model.step(disc, s, &x, &u, &p).as_slice().to_vec()
    };
    let cost = |z: &[f64]| {
        let (x, u, p) = split(z);
        vec![model.stage_cost(s, &x, &u, &p)]
    };
    let ham = |z: &[f64]| {
        let (x, u, p) = split(z);
        let f = model.step(disc, s, &x, &u, &p);
        model.stage_cost(s, &x, &u, &p) + f.iter().zip(lam).map(|(a, b)| a * b).sum::<f64>()
    };
    let zf: Vec<f64> = x.iter().chain(p).copied().collect();
    let fin_z = |zf: &[f64]| model.final_cost(&zf[..n], &zf[n..]);

    let h = 1e-3;
    let jf = jacobian(&step, &z, h);
    let jc = jacobian(&cost, &z, h);
    let hh = hessian(&ham, &z, n + m, h);
    let hf = hessian(&fin_z, &zf, n, h);
    let gf = jacobian(&|zf: &[f64]| vec![fin_z(zf)], &zf, h);

    let sj = model.stage_jacobian(disc, s, x, u, p, &wrt);
    let sd = model.stage_derivs(disc, s, x, u, p, lam, &wrt);
    let fd = model.final_derivs(x, p, &wrt);
    let (xs, us, ps) = (0..n, n..n + m, n + m..n + m + r);
    vec![
        ("F", rel_err(&|i, j| sj.fx[(i, j)], &jf, 0..n, xs.clone())),
        ("G", rel_err(&|i, j| sj.fu[(i, j)], &jf, 0..n, us.clone())),
        ("E", rel_err(&|i, j| sj.fp[(i, j)], &jf, 0..n, ps.clone())),
        ("c_x", rel_err(&|_, j| sj.cx[j], &jc, 0..1, xs.clone())),
        ("c_u", rel_err(&|_, j| sj.cu[j], &jc, 0..1, us.clone())),
        (
            "derivs F",
            rel_err(&|i, j| sd.fx[(i, j)], &jf, 0..n, xs.clone()),
        ),
        (
            "derivs G",
            rel_err(&|i, j| sd.fu[(i, j)], &jf, 0..n, us.clone()),
        ),
        (
            "derivs E",
            rel_err(&|i, j| sd.fp[(i, j)], &jf, 0..n, ps.clone()),
        ),
        (
            "H_xx",
            rel_err(&|i, j| sd.hxx[(i, j)], &hh, xs.clone(), xs.clone()),
        ),
        (
            "H_xu",
            rel_err(&|i, j| sd.hxu[(i, j)], &hh, xs.clone(), us.clone()),
        ),
        (
            "H_uu",
            rel_err(&|i, j| sd.huu[(i, j)], &hh, us.clone(), us.clone()),
        ),
        (
            "H_xθ",
            rel_err(&|i, j| sd.hxp[(i, j)], &hh, xs.clone(), ps.clone()),
        ),
        (
            "H_uθ",
            rel_err(&|i, j| sd.hup[(i, j)], &hh, us.clone(), ps.clone()),
        ),
        ("h_x", rel_err(&|_, j| fd.hx[j], &gf, 0..1, 0..n)),
        ("h_xx", rel_err(&|i, j| fd.hxx[(i, j)], &hf, 0..n, 0..n)),
        ("h_xθ", rel_err(&|i, j| fd.hxp[(i, j)], &hf, 0..n, n..n + r)),
    ]
}
