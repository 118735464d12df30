//! `ioc.distributed` — distributed IOC of thesis §2.5 (E11, E12): segments of a trajectory
//! held by processors on a graph; each effective segment gives a costate-free constraint
//! `R(ξ) ω = 0`, and the processors solve `min ½ Σ_i ‖R(S_i) ω‖²` s.t. `ω₁ = 1` by the
//! step-size-free iteration (2.99–2.100), one thread per processor, exchanging only their
//! estimates with their neighbours through channels.

use super::{demo, failed, record_weights, Jacobians, Recovery};
use nalgebra::{DMatrix, DVector};
use oclab_core::store::ParamKind;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use rand_distr::{Distribution, StandardNormal};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

/// `ioc.distributed`.
pub struct IocDistributed;

/// A processor graph: segments per processor and neighbours (without the processor itself).
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    /// `segments[i]`: the segments `[t, t̄]` processor `i` holds (processors are numbered from
    /// 1 in the manifest, from 0 here).
    pub segments: Vec<Vec<(usize, usize)>>,
    /// `neighbours[i]`: the processors `i` exchanges with (not `i`).
    pub neighbours: Vec<Vec<usize>>,
}

impl Network {
    /// Parses `segments = "1: 10-15 20-25; 2: 30-31; …"` and `edges = "1-2 1-3 …"`; the error
    /// names the part that is wrong. Every processor must appear in `segments` (an empty list
    /// is allowed: `"3:"`), and the graph must be connected.
    pub fn parse(segments: &str, edges: &str) -> Result<Self, String> {
        let mut lists: Vec<(usize, Vec<(usize, usize)>)> = Vec::new();
        for part in segments.split(';').map(str::trim).filter(|p| !p.is_empty()) {
            let (id, list) = part
                .split_once(':')
                .ok_or_else(|| format!("settings.segments: `{part}` is not `PROCESSOR: t-t̄ …`"))?;
            let id: usize = id.trim().parse().ok().filter(|&i| i >= 1).ok_or_else(|| {
                format!("settings.segments: `{id}` is not a processor number (1, 2, …)")
            })?;
            let mut segs = Vec::new();
            for s in list.split_whitespace() {
                let bad = || {
                    format!("settings.segments: `{s}` (processor {id}) is not a segment `t-t̄` with t ≤ t̄")
                };
                let (a, b) = s.split_once('-').ok_or_else(bad)?;
                let (a, b): (usize, usize) =
                    (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
                if a > b {
                    return Err(bad());
                }
                segs.push((a, b));
            }
            if lists.iter().any(|(i, _)| *i == id) {
                return Err(format!("settings.segments: processor {id} is listed twice"));
            }
            lists.push((id, segs));
        }
        let count = lists.len();
        if count == 0 {
            return Err("settings.segments: no processors (e.g. \"1: 10-20; 2: 30-40\")".into());
        }
        lists.sort_by_key(|(i, _)| *i);
        if lists.iter().enumerate().any(|(k, (i, _))| *i != k + 1) {
            return Err(format!(
                "settings.segments: the processors must be numbered 1 … {count} (got {:?})",
                lists.iter().map(|(i, _)| *i).collect::<Vec<_>>()
            ));
        }
        let mut neighbours = vec![Vec::new(); count];
        for e in edges
            .split([',', ' '])
            .map(str::trim)
            .filter(|e| !e.is_empty())
        {
            let bad = || {
                format!("settings.edges: `{e}` is not an edge `i-j` between processors 1 … {count}")
            };
            let (a, b) = e.split_once('-').ok_or_else(bad)?;
            let (a, b): (usize, usize) =
                (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
            if a == b || a == 0 || b == 0 || a > count || b > count {
                return Err(bad());
            }
            if !neighbours[a - 1].contains(&(b - 1)) {
                neighbours[a - 1].push(b - 1);
                neighbours[b - 1].push(a - 1);
            }
        }
        let network = Self {
            segments: lists.into_iter().map(|(_, s)| s).collect(),
            neighbours,
        };
        let reached = network.reachable_from_first();
        if reached.len() < count {
            let missing: Vec<usize> = (0..count)
                .filter(|i| !reached.contains(i))
                .map(|i| i + 1)
                .collect();
            return Err(format!(
                "settings.edges: the processor graph is not connected — processors {missing:?} cannot reach processor 1, so they could never agree (add edges)"
            ));
        }
        Ok(network)
    }

    /// The processors reachable from processor 0.
    fn reachable_from_first(&self) -> Vec<usize> {
        let mut seen = vec![0];
        let mut k = 0;
        while k < seen.len() {
            for &j in &self.neighbours[seen[k]] {
                if !seen.contains(&j) {
                    seen.push(j);
                }
            }
            k += 1;
        }
        seen
    }

    /// `d_i = |N_i|`, the neighbour set with `i` itself.
    pub fn degree(&self, i: usize) -> usize {
        self.neighbours[i].len() + 1
    }
}

/// `R̃ = Nᵀ H1` with `N` an orthonormal basis of `range(H2)^⊥` (Lemma 2.5.1: `R̃ᵀR̃ = RᵀR` for
/// `R = (I − H2 H2⁺) H1`), or `None` when the segment is not IOC-effective (rank H2 < n, by
/// singular values of `H2/‖H2‖_F` above `tolerance`).
pub fn reduced_constraint(h: &Recovery, tolerance: f64) -> Option<DMatrix<f64>> {
    let (rows, n) = h.h2.shape();
    let norm = h.h2.norm();
    if rows < n || norm == 0.0 {
        return None;
    }
    // Full U of H2 from the SVD of H2 padded to a square (rows × rows) matrix.
    let mut square = DMatrix::zeros(rows, rows);
    square.columns_mut(0, n).copy_from(&(&h.h2 / norm));
    let svd = square.svd(true, false);
    let u = svd.u.expect("asked for U");
    let mut order: Vec<usize> = (0..rows).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    if svd.singular_values[order[n - 1]] <= tolerance {
        return None;
    }
    let complement = DMatrix::from_fn(rows, rows - n, |i, j| u[(i, order[n + j])]);
    Some(complement.tr_mul(&h.h1))
}

/// One processor's state `(ω_i, μ_i, υ_i)` of the iteration (2.99–2.100).
#[derive(Clone, Debug, PartialEq)]
pub struct AgentState {
    /// Local estimate ω_i.
    pub omega: DVector<f64>,
    /// Multiplier of the normalization `αᵀω_i = 1`.
    pub mu: f64,
    /// Multiplier of the consensus constraint.
    pub upsilon: DVector<f64>,
}

/// Processor `i`'s constants: `G_i = (R_iᵀR_i + αα'/d_i + 2 d_i I)⁻¹` and `d_i`.
pub struct Agent {
    g: DMatrix<f64>,
    d: f64,
}

impl Agent {
    /// The agent of a processor with `RᵀR = rtr` and degree `d` (self included), `α = e_1`.
    pub fn new(rtr: &DMatrix<f64>, d: usize) -> Self {
        let r = rtr.nrows();
        let d = d as f64;
        let mut m = rtr + DMatrix::identity(r, r) * (2.0 * d);
        m[(0, 0)] += 1.0 / d;
        let g = m.try_inverse().expect("RᵀR + 2dI is positive definite");
        Self { g, d }
    }

    /// The next state from the own state and the iteration-k `(ω_j, υ_j)` of every j ∈ N_i
    /// (`others`, the neighbours without i).
    pub fn step(&self, own: &AgentState, others: &[(DVector<f64>, DVector<f64>)]) -> AgentState {
        let d = self.d;
        let r = own.omega.len();
        let alpha = DVector::from_fn(r, |i, _| if i == 0 { 1.0 } else { 0.0 });
        let mut s = &own.omega + &own.upsilon;
        let mut omega_sum = own.omega.clone();
        for (w, v) in others {
            s += w + v;
            omega_sum += w;
        }
        let y = &own.omega * d - &alpha * own.mu - &own.upsilon * d + &alpha / d;
        let omega = &self.g * (y + s);
        let mu = own.mu + (omega[0] - 1.0) / d;
        let upsilon = &own.upsilon + &omega - omega_sum / d;
        AgentState { omega, mu, upsilon }
    }
}

/// The iteration's matrix `Q = M⁻¹N` (spec §6.5) over `h = (ω̄, μ̄, ῡ)`, from each
/// processor's `RᵀR` and the network.
pub fn iteration_matrix(rtr: &[DMatrix<f64>], network: &Network) -> DMatrix<f64> {
    let (count, r) = (rtr.len(), rtr[0].nrows());
    let size = count * (2 * r + 1);
    let (mut m, mut nm) = (DMatrix::zeros(size, size), DMatrix::zeros(size, size));
    let omega = |i: usize| i * r;
    let mu = |i: usize| count * r + i;
    let upsilon = |i: usize| count * (r + 1) + i * r;
    for i in 0..count {
        let d = network.degree(i) as f64;
        for a in 0..r {
            for b in 0..r {
                m[(omega(i) + a, omega(i) + b)] = rtr[i][(a, b)];
            }
            m[(omega(i) + a, omega(i) + a)] += d;
            m[(omega(i) + a, upsilon(i) + a)] = d;
            m[(upsilon(i) + a, omega(i) + a)] = -d;
            m[(upsilon(i) + a, upsilon(i) + a)] = d;
            nm[(omega(i) + a, omega(i) + a)] = d;
            nm[(upsilon(i) + a, upsilon(i) + a)] = d;
            for j in std::iter::once(i).chain(network.neighbours[i].iter().copied()) {
                nm[(omega(i) + a, upsilon(j) + a)] = 1.0;
                nm[(upsilon(i) + a, omega(j) + a)] = -1.0;
            }
        }
        m[(omega(i), mu(i))] = 1.0;
        m[(mu(i), omega(i))] = -1.0;
        m[(mu(i), mu(i))] = d;
        nm[(mu(i), mu(i))] = d;
    }
    m.try_inverse().expect("M is invertible") * nm
}

/// ρ₂: the largest modulus among the eigenvalues of `q` other than 1 (the eigenvalue 1 is
/// semisimple; the iteration converges at rate ρ₂^k, Theorem 2.5.2).
/// Computed by faer's nonsymmetric eigensolver (nalgebra's Schur iteration does not return on
/// these matrices, whose eigenvalue 1 is highly repeated); `None` if it fails.
pub fn second_spectral_radius(q: &DMatrix<f64>) -> Option<f64> {
    let m = faer::Mat::<f64>::from_fn(q.nrows(), q.ncols(), |i, j| q[(i, j)]);
    let eigenvalues = m.eigenvalues().ok()?;
    Some(
        eigenvalues
            .iter()
            .map(|e| ((e.re - 1.0).hypot(e.im), e.re.hypot(e.im)))
            .filter(|&(from_one, _)| from_one > 1e-7)
            .map(|(_, modulus)| modulus)
            .fold(0.0, f64::max),
    )
}

/// The centralized solution of (2.95): `[ΣRᵀR α; αᵀ 0][ω; μ] = [0; 1]`.
pub fn centralized_solution(rtr: &[DMatrix<f64>]) -> Option<DVector<f64>> {
    let r = rtr[0].nrows();
    let mut kkt = DMatrix::zeros(r + 1, r + 1);
    for m in rtr {
        let mut v = kkt.view_mut((0, 0), (r, r));
        v += m;
    }
    kkt[(0, r)] = 1.0;
    kkt[(r, 0)] = 1.0;
    let mut rhs = DVector::zeros(r + 1);
    rhs[r] = 1.0;
    kkt.lu().solve(&rhs).map(|z| z.rows(0, r).clone_owned())
}

impl Method for IocDistributed {
    fn name(&self) -> &'static str {
        "ioc.distributed"
    }
    fn summary(&self) -> &'static str {
        "distributed IOC (thesis §2.5): processors on a graph, each with trajectory segments, agree on ω by a step-size-free iteration, one thread per processor"
    }
    fn help(&self) -> &'static str {
        "Features: the learned parameters (as ioc.recovery), normalized ω₁ = 1. `segments` lists each processor's \
         segments [t, t̄] of trajectory `demo` (\"1: 10-15 20-25; 2: 30-31\"), `edges` the undirected graph \
         (\"1-2 1-3\"; it must be connected). Each segment's recovery matrix is built in convention B (the \
         u-equations of every point t … t̄, unknown λ_{t̄+1}; spec §6.1, the only reading that reproduces §2.5.3; \
         `convention = \"a\"` uses H(t, t̄ − t) as the text writes it). A segment is IOC-effective when rank H2 = n \
         (Definition 2.5.1); its constraint is R̃ = Nᵀ H1 with N spanning range(H2)^⊥ (Lemma 2.5.1). Per segment \
         (metrics at step 0): `segment/<t>-<t̄>/effective`, `segment/<t>-<t̄>/rank` (rank R). If the stacked R of all \
         processors has rank < r − 1 the run stops with the verdict \"not identifiable\" (Theorem 2.5.1) and no \
         estimate. Otherwise each processor, in its own thread, runs (2.99–2.100) from random (ω_i, μ_i, υ_i) for \
         `iterations`, sending its (ω_i, υ_i) to its neighbours and receiving theirs through channels every \
         iteration. Logs after iteration 1 and every `log_every` iterations (the step is the iteration count): `weight_error` = (1/N) Σ_i ‖ω_i − ω‖² (eq. 2.107), \
         `consensus_error` = (1/N) Σ_i ‖ω_i − ω̄‖² (ω̄ the processors' mean), `solution_error` = max_i ‖ω_i − ω_c‖ \
         (ω_c the centralized solution of (2.95)); at step 0 `spectral_radius` ρ₂ of the iteration matrix \
         Q = M⁻¹N (Theorem 2.5.2: the error decays as ρ₂^k) and `centralized_weight_error` (eq. 2.107 of ω_c). \
         Final parameters: the processors' mean. `normalize_segments` scales each R to unit Frobenius norm \
         (the rate depends on the data's scale, spec §6.5; on consistent data the solution is the same)."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::text("segments", "1: 10-20", "each processor's segments [t, t̄]: \"1: 10-15 20-25; 2: 30-31\" (processors 1 … N)"),
            SettingSpec::text("edges", "", "the processor graph's undirected edges: \"1-2 1-3 2-4\" (connected)"),
            SettingSpec::int("iterations", 30000, "iterations of the distributed update (thesis: 3·10⁴)").at_least(0.0),
            SettingSpec::int("log_every", 10, "log the errors every this many iterations (and the last)").at_least(1.0),
            SettingSpec::choice("convention", &["b", "a"], "segment recovery matrix: `b` (u-equations of every point t … t̄; reproduces §2.5.3) or `a` (H(t, t̄ − t), as the text writes)"),
            SettingSpec::float("rank_tolerance", 1e-8, "singular values relative to the largest above this count, for rank H2 (effectiveness) and rank R").at_least(0.0),
            SettingSpec::flag("normalize_segments", false, "scale each segment's R to ‖R‖_F = 1 (the convergence rate depends on the data's scale; noise-free, the solution is the same)"),
            SettingSpec::int("demo", 0, "which trajectory of the data (0-based)").at_least(0.0),
        ]
    }
    fn needs_data(&self) -> bool {
        true
    }
    fn needs_learned_params(&self) -> bool {
        true
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let traj = demo(task, settings)?;
        let network =
            Network::parse(settings.text("segments"), settings.text("edges")).map_err(failed)?;
        let jac = Jacobians::new(task.model(), &task.disc, &task.params, &task.learn, traj);
        let tolerance = settings.float("rank_tolerance");
        let names = task.learned_names();
        let r = names.len();
        let truth = DVector::from_vec(task.learned_truth());
        if truth[0] == 0.0 {
            return Err(failed(format!(
                "the first learned weight `{}` is normalized to 1 (ω₁ = 1), but its true value is 0: put a relevant feature first in `learn`",
                names[0]
            )));
        }
        let truth = &truth / truth[0];

        // Each processor's constraints, segment by segment.
        let last = jac.len().saturating_sub(1);
        let mut rtr = Vec::with_capacity(network.segments.len());
        let mut stacked: Vec<DMatrix<f64>> = Vec::new();
        for (i, segs) in network.segments.iter().enumerate() {
            let mut sum = DMatrix::zeros(r, r);
            for &(t, t_bar) in segs {
                let name = format!("segment/{t}-{t_bar}");
                let needed = if settings.text("convention") == "a" {
                    t_bar + 1
                } else {
                    t_bar
                };
                if needed > last || (settings.text("convention") == "a" && t_bar == t) {
                    return Err(failed(format!(
                        "processor {}: segment [{t}, {t_bar}] is outside the data (convention {} needs the points {t} … {needed} with a control, the trajectory has 0 … {last}{})",
                        i + 1,
                        settings.text("convention"),
                        if t_bar == t { "; convention a needs t̄ > t" } else { "" }
                    )));
                }
                let h = match settings.text("convention") {
                    "a" => jac
                        .growth(t, super::Form::Plain)
                        .up_to(t_bar - t)
                        .last()
                        .expect("t̄ > t"),
                    _ => jac.segment_b(t, t_bar),
                };
                let reduced = reduced_constraint(&h, tolerance);
                ctx.metric(
                    &format!("{name}/effective"),
                    0,
                    f64::from(u8::from(reduced.is_some())),
                )?;
                let Some(mut reduced) = reduced else { continue };
                let norm = reduced.norm();
                if settings.flag("normalize_segments") && norm > 0.0 {
                    reduced /= norm;
                }
                let rank = matrix_rank(&reduced, tolerance);
                ctx.metric(&format!("{name}/rank"), 0, rank as f64)?;
                sum += reduced.tr_mul(&reduced);
                stacked.push(reduced);
            }
            rtr.push(sum);
        }
        let all = stack(&stacked, r);
        let rank = matrix_rank(&all, tolerance);
        ctx.metric("rank", 0, rank as f64)?;
        record_weights(ctx, ParamKind::True, task, truth.as_slice())?;
        if rank + 1 < r {
            ctx.stopped(&format!(
                "not identifiable: the effective segments' stacked R has rank {rank} < r − 1 = {} (Theorem 2.5.1) — add segments or longer ones",
                r - 1
            ))?;
            return Ok(());
        }
        let central = centralized_solution(&rtr)
            .ok_or_else(|| failed("the centralized KKT system of (2.95) is singular"))?;
        let q = iteration_matrix(&rtr, &network);
        let rho = second_spectral_radius(&q)
            .ok_or_else(|| failed("the eigenvalues of the iteration matrix did not converge"))?;
        ctx.metric("spectral_radius", 0, rho)?;
        let error = |w: &[DVector<f64>]| {
            w.iter().map(|w| (w - &truth).norm_squared()).sum::<f64>() / w.len() as f64
        };
        ctx.metric(
            "centralized_weight_error",
            0,
            (&central - &truth).norm_squared(),
        )?;

        // Random initial states, then one thread per processor.
        let mut rng = ctx.rng(21);
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        let initial: Vec<AgentState> = (0..network.segments.len())
            .map(|_| AgentState {
                omega: DVector::from_fn(r, |_, _| normal()),
                mu: normal(),
                upsilon: DVector::from_fn(r, |_, _| normal()),
            })
            .collect();
        let iterations = settings.count("iterations");
        let log_every = settings.count("log_every").max(1);
        let finals = run_agents(&network, &rtr, initial, iterations, |k, omegas| {
            if k == 0 || (k + 1) % log_every == 0 || k + 1 == iterations {
                let count = omegas.len() as f64;
                let mean = omegas.iter().fold(DVector::zeros(r), |a, w| a + w) / count;
                let consensus = omegas
                    .iter()
                    .map(|w| (w - &mean).norm_squared())
                    .sum::<f64>()
                    / count;
                let distance = omegas
                    .iter()
                    .map(|w| (w - &central).norm())
                    .fold(0.0, f64::max);
                let step = k as u64 + 1;
                ctx.metrics(
                    step,
                    &[
                        ("weight_error", error(omegas)),
                        ("consensus_error", consensus),
                        ("solution_error", distance),
                    ],
                )?;
                ctx.progress(step, iterations as u64, error(omegas));
            }
            ctx.check_cancel()
        })?;
        let mean = finals.iter().fold(DVector::zeros(r), |a, s| a + &s.omega) / finals.len() as f64;
        record_weights(ctx, ParamKind::Final, task, mean.as_slice())?;
        let omegas: Vec<DVector<f64>> = finals.iter().map(|s| s.omega.clone()).collect();
        ctx.stopped(&format!(
            "{iterations} iterations: e_ω (2.107) = {:.3e}, ρ₂ = {rho:.6}; identifiable (rank R = r − 1 = {})",
            error(&omegas),
            r - 1
        ))?;
        Ok(())
    }
}

/// Runs the agents for `iterations`, one thread each, exchanging `(ω, υ)` with their
/// neighbours through channels (one per directed edge, so messages arrive in iteration order);
/// `observe(k, ω_1..ω_N)` sees every iteration's estimates on the calling thread and may stop
/// the run with an error. Returns the final states.
pub fn run_agents(
    network: &Network,
    rtr: &[DMatrix<f64>],
    initial: Vec<AgentState>,
    iterations: usize,
    mut observe: impl FnMut(usize, &[DVector<f64>]) -> Result<(), MethodError>,
) -> Result<Vec<AgentState>, MethodError> {
    type Message = (DVector<f64>, DVector<f64>);
    let count = initial.len();
    // outboxes[i]: senders to i's neighbours; inboxes[i]: a receiver per neighbour, in the
    // order of network.neighbours[i].
    let mut outboxes: Vec<Vec<mpsc::Sender<Message>>> = vec![Vec::new(); count];
    let mut inboxes: Vec<Vec<mpsc::Receiver<Message>>> = (0..count).map(|_| Vec::new()).collect();
    for (i, neighbours) in network.neighbours.iter().enumerate() {
        for &j in neighbours {
            let (tx, rx) = mpsc::channel();
            outboxes[j].push(tx);
            inboxes[i].push(rx);
        }
    }
    let mut reports = Vec::with_capacity(count);
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let mut handles = Vec::with_capacity(count);
        for (i, ((state, inbox), outbox)) in
            initial.into_iter().zip(inboxes).zip(outboxes).enumerate()
        {
            let agent = Agent::new(&rtr[i], network.degree(i));
            let (report, reports_rx) = mpsc::channel::<DVector<f64>>();
            reports.push(reports_rx);
            let stop = &stop;
            handles.push(scope.spawn(move || {
                let mut state = state;
                for _ in 0..iterations {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    for tx in &outbox {
                        if tx
                            .send((state.omega.clone(), state.upsilon.clone()))
                            .is_err()
                        {
                            return state;
                        }
                    }
                    let mut others: Vec<Message> = Vec::with_capacity(inbox.len());
                    for rx in &inbox {
                        match rx.recv() {
                            Ok(message) => others.push(message),
                            Err(_) => return state,
                        }
                    }
                    state = agent.step(&state, &others);
                    if report.send(state.omega.clone()).is_err() {
                        return state;
                    }
                }
                state
            }));
        }
        let mut result = Ok(());
        let mut current = vec![DVector::zeros(0); count];
        'outer: for k in 0..iterations {
            for (i, rx) in reports.iter().enumerate() {
                match rx.recv() {
                    Ok(w) => current[i] = w,
                    Err(_) => break 'outer,
                }
            }
            if let Err(e) = observe(k, &current) {
                result = Err(e);
                stop.store(true, Ordering::Relaxed);
                break;
            }
        }
        // Dropping the report receivers unblocks agents that ran ahead.
        drop(reports);
        let finals: Vec<AgentState> = handles
            .into_iter()
            .map(|h| h.join().expect("agent thread"))
            .collect();
        result.map(|()| finals)
    })
}

/// Rows of `blocks` stacked (r columns; no rows when empty).
fn stack(blocks: &[DMatrix<f64>], r: usize) -> DMatrix<f64> {
    let rows = blocks.iter().map(DMatrix::nrows).sum();
    let mut out = DMatrix::zeros(rows, r);
    let mut at = 0;
    for b in blocks {
        out.rows_mut(at, b.nrows()).copy_from(b);
        at += b.nrows();
    }
    out
}

/// Singular values above `tolerance` times the largest.
fn matrix_rank(m: &DMatrix<f64>, tolerance: f64) -> usize {
    if m.nrows() == 0 {
        return 0;
    }
    let s = m.singular_values();
    let top = s.max();
    if top == 0.0 {
        return 0;
    }
    s.iter().filter(|&&v| v > tolerance * top).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 2.4's graph with random constraints R_i (r = 4) of rank ≤ 3 sharing the kernel
    /// ω = [1, 5, 4, 1], scaled so the iteration converges in a few thousand steps.
    fn instance() -> (Network, Vec<DMatrix<f64>>, DVector<f64>) {
        let network = Network::parse(
            "1: 10-15 20-25; 2: 30-31; 3: 50-52 61-65; 4: 65-66; 5: 75-78 90-97",
            "1-2 1-3 2-4 3-4 4-5",
        )
        .unwrap();
        let omega = DVector::from_column_slice(&[1.0, 5.0, 4.0, 1.0]);
        let mut seed = 3_u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let rtr = (0..5)
            .map(|i| {
                let rows = if i == 1 { 0 } else { 3 };
                let mut r = DMatrix::from_fn(rows, 4, |_, _| next() * 3.0);
                for mut row in r.row_iter_mut() {
                    let c = row.dot(&omega.transpose()) / omega.norm_squared();
                    row -= omega.transpose() * c;
                }
                r.tr_mul(&r)
            })
            .collect();
        (network, rtr, omega)
    }

    #[test]
    fn one_agent_step_is_one_step_of_the_compact_iteration() {
        // Spec T13: the per-agent rule (2.99–2.100) equals h ← Q h + q, q = M⁻¹[0; −1; 0].
        let (network, rtr, _) = instance();
        let (n, r) = (5, 4);
        let states: Vec<AgentState> = (0..n)
            .map(|i| AgentState {
                omega: DVector::from_fn(r, |k, _| (i * 7 + k) as f64 * 0.1 - 1.0),
                mu: 0.3 * i as f64,
                upsilon: DVector::from_fn(r, |k, _| (i + 2 * k) as f64 * -0.05),
            })
            .collect();
        let pack = |s: &[AgentState]| {
            let mut h = Vec::new();
            s.iter().for_each(|a| h.extend(a.omega.iter()));
            s.iter().for_each(|a| h.push(a.mu));
            s.iter().for_each(|a| h.extend(a.upsilon.iter()));
            DVector::from_vec(h)
        };
        let next: Vec<AgentState> = (0..n)
            .map(|i| {
                let agent = Agent::new(&rtr[i], network.degree(i));
                let others: Vec<_> = network.neighbours[i]
                    .iter()
                    .map(|&j| (states[j].omega.clone(), states[j].upsilon.clone()))
                    .collect();
                agent.step(&states[i], &others)
            })
            .collect();
        let q = iteration_matrix(&rtr, &network);
        // The per-agent map is affine, h ← Q h + q: its offset q is the step from h = 0.
        let zeros: Vec<AgentState> = (0..n)
            .map(|_| AgentState {
                omega: DVector::zeros(r),
                mu: 0.0,
                upsilon: DVector::zeros(r),
            })
            .collect();
        let offset: Vec<AgentState> = (0..n)
            .map(|i| {
                Agent::new(&rtr[i], network.degree(i)).step(
                    &zeros[i],
                    &vec![(DVector::zeros(r), DVector::zeros(r)); network.neighbours[i].len()],
                )
            })
            .collect();
        let want = &q * pack(&states) + pack(&offset);
        let got = pack(&next);
        assert!(
            (&got - &want).amax() <= 1e-12 * want.amax(),
            "{:e}",
            (&got - &want).amax()
        );
    }

    #[test]
    fn the_threads_converge_to_the_centralized_solution_at_the_computed_rate() {
        let (network, rtr, omega) = instance();
        let central = centralized_solution(&rtr).unwrap();
        assert!((&central - &omega).amax() <= 1e-10, "{central:?}");
        let rho = second_spectral_radius(&iteration_matrix(&rtr, &network)).unwrap();
        assert!(rho > 0.0 && rho < 1.0, "ρ₂ = {rho}");
        let initial: Vec<AgentState> = (0..5)
            .map(|i| AgentState {
                omega: DVector::from_fn(4, |k, _| ((i + k) % 3) as f64 - 1.0),
                mu: 0.5,
                upsilon: DVector::from_fn(4, |k, _| 0.1 * k as f64),
            })
            .collect();
        let mut errors = Vec::new();
        let iterations = 4000;
        let finals = run_agents(&network, &rtr, initial, iterations, |_, w| {
            errors.push(w.iter().map(|w| (w - &central).norm()).fold(0.0, f64::max));
            Ok(())
        })
        .unwrap();
        assert_eq!(errors.len(), iterations);
        let last = *errors.last().unwrap();
        assert!(
            finals.iter().all(|s| (&s.omega - &central).amax() <= 1e-8),
            "error {last:e}"
        );
        // The measured rate over a stretch well above rounding, against ρ₂.
        let (a, b) = (200, 1200);
        let measured = (errors[b] / errors[a]).powf(1.0 / (b - a) as f64);
        println!("ρ₂ = {rho:.6}, measured {measured:.6}, final error {last:.2e}");
        assert!(
            (measured - rho).abs() <= 0.1 * (1.0 - rho) + 1e-3,
            "measured {measured} vs ρ₂ {rho}"
        );
    }

    #[test]
    fn bad_graphs_and_segment_lists_are_refused_with_the_reason() {
        for (segments, edges, want) in [
            ("1: 10-20; 2: 30-40", "", "not connected"),
            ("1: 10-20; 3: 30-40", "1-3", "numbered 1 … 2"),
            ("1: 20-10", "", "t ≤ t̄"),
            ("1: 10-20; 2: 5-6", "1-3", "between processors 1 … 2"),
            ("", "", "no processors"),
        ] {
            let e = Network::parse(segments, edges).unwrap_err();
            assert!(e.contains(want), "{segments} / {edges}: {e}");
        }
    }
}
