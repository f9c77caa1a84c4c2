//! Seating the hand on the contacts a heatmap gives, before any refinement: where the palm can
//! be so that every contact is in reach of its fingertip. The candidates come from the hand's
//! own reachable fingertip configurations (the workspace samples the label generator draws
//! from): for each assignment of fingertips to contacts, combinations of samples are fitted
//! onto the contacts (Kabsch, the palm anchored behind them), turned about the axis one or two
//! contacts leave free, and ranked by how well their fingertips land. The best are then placed
//! the way the generator places fingers (`rigid::seat_group`: finger IK onto the contacts,
//! idle fingers out of the way, the generator's exact judge), and the first few that hold are
//! the seats refinement starts from.

use super::init::kabsch;
use crate::hand::HandModel;
use crate::rigid::scene::Scene;
use crate::rigid::{self, HandContext, LabelParams, Partial, Stats, TipTarget};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
/// How hard seating looks.
pub struct SeatParams {
    /// Random combinations of workspace samples fitted per assignment of fingertips to contacts
    /// (besides the rest pose).
    pub combinations: usize,
    /// Combinations of workspace samples spaced as the contacts are (see `matched`), fitted
    /// per assignment besides the random ones.
    pub matched: usize,
    /// Turns about the axis one or two contacts leave free, per fitted pose.
    pub turns: usize,
    /// With one contact, tilts of each turned pose about the contact, per tangent direction
    /// (see `tilted`).
    pub tilts: usize,
    /// Directions the palm looks at the contacts from, spread over the sphere (the facing
    /// family; those from behind the contacts are left out).
    pub views: usize,
    /// Palm poses whose fingers are placed, best fit first.
    pub tries: usize,
    /// Seats returned at most.
    pub seats: usize,
}

impl SeatParams {
    /// The second, harder look when no seat held: three times the turns about the free axis
    /// (the band of rolls where a gripper clears the object can be narrower than the default
    /// 45-degree steps), a single contact also touched at an angle, and twice the tries.
    pub fn wider(&self) -> SeatParams {
        SeatParams { turns: self.turns * 3, tilts: self.tilts.max(2), tries: self.tries * 2, ..self.clone() }
    }
}

impl Default for SeatParams {
    fn default() -> Self {
        Self { combinations: 24, matched: 8, turns: 8, tilts: 0, views: 24, tries: 24, seats: 3 }
    }
}

/// A hand configuration touching the contacts: no penetration beyond the generator's tolerance,
/// no self-collision, idle fingers clear, judged on the exact geometry.
#[derive(Clone, Debug)]
pub struct Seat {
    /// Palm pose (object frame).
    pub palm_pose: Isometry3<f64>,
    /// Joint values.
    pub q: Vec<f64>,
    /// The fingertip on each contact.
    pub tips: Vec<usize>,
    /// Deepest penetration into the object (m).
    pub penetration: f64,
}

/// One palm pose to try: the fit of sampled fingertips onto the contacts.
struct Candidate {
    pose: Isometry3<f64>,
    /// Joint values the fit used (workspace samples for the fingers on contacts, rest elsewhere).
    q: Vec<f64>,
    tips: Vec<usize>,
    /// Root mean square distance of the fitted fingertips from their targets, plus penalties
    /// for a palm that does not face the way the generator's would and for free fingertips
    /// of a placed group that start inside the object (m).
    score: f64,
    /// Which configuration it came from: a few tries per configuration at most, so that one
    /// good fit turned eight ways does not take every try.
    source: usize,
}

/// Seats for the hand on cloud points `contacts` of `scene`, best fit first, each handed to
/// `take` as soon as it is found; stops when `take` returns true (the caller has what it
/// wanted) or after `params.seats` seats. Deterministic for a given `rng` state. Returns what
/// placing the fingers met (the generator's rejection tally).
pub fn seat_each(
    scene: &Scene,
    ctx: &HandContext,
    label: &LabelParams,
    contacts: &[usize],
    params: &SeatParams,
    rng: &mut impl Rng,
    mut take: impl FnMut(Seat) -> bool,
) -> Stats {
    let hand = ctx.hand;
    let mut stats = Stats::default();
    if contacts.is_empty() || contacts.len() > hand.tips.len() {
        return stats;
    }
    let mut candidates = Vec::new();
    let all = assignments(contacts.len(), hand.tips.len());
    // The rest pose, the random combinations and the matched ones, per assignment.
    let fitted_sources = 1 + params.combinations + params.matched;
    for (a, tips) in all.iter().enumerate() {
        candidates.extend(fits(scene, ctx, contacts, tips, params, a * fitted_sources, rng));
    }
    candidates.extend(facing(scene, ctx, contacts, &all, params, all.len() * fitted_sources));
    // Best fit first; ties keep the order they were made in (stable sort).
    candidates.sort_by(|a, b| a.score.total_cmp(&b.score));
    // Three or more contacts fix the palm pose: the best candidates then alternate between
    // the best workspace sample per finger at the pose and the pose fitting those samples
    // (ICP), which finds combinations no random draw would.
    if contacts.len() >= 3 {
        let polished = candidates.len().min(ICP_CANDIDATES);
        for c in &mut candidates[..polished] {
            icp(scene, ctx, contacts, c);
        }
        candidates.sort_by(|a, b| a.score.total_cmp(&b.score));
    }
    let tol = label.penetration_tolerance;
    let mut seats = 0;
    let mut tried = 0;
    let mut per_source = std::collections::BTreeMap::<usize, usize>::new();
    let mut tried_prints = Vec::new();
    for c in candidates {
        if tried == params.tries || seats == params.seats {
            break;
        }
        if per_source.get(&c.source).is_some_and(|&n| n >= TRIES_PER_SOURCE) {
            continue;
        }
        // A symmetric hand turned onto itself (a gripper's jaws swapped), or two fits that
        // met, is one configuration: placing it again would fail the same way.
        let print = Footprint::of(hand, &c);
        if tried_prints.iter().any(|f: &Footprint| f.same(&print)) {
            continue;
        }
        let world = rigid::world_of(hand, &c.pose, &c.q);
        if rigid::links_penetrate(scene, hand, &world, &ctx.palm_links, tol) {
            stats.palm_collision += 1;
            continue;
        }
        // As in the generator: a finger that starts inside the object ends there too.
        if fingers_start_inside(scene, ctx, &c, &world) {
            stats.finger_penetration += 1;
            continue;
        }
        *per_source.entry(c.source).or_default() += 1;
        tried_prints.push(print);
        tried += 1;
        stats.attempts += 1;
        if let Some(s) = place(scene, ctx, label, contacts, c, &mut stats, rng) {
            stats.accepted += 1;
            seats += 1;
            if take(s) {
                break;
            }
        }
    }
    stats
}

/// Where a candidate puts the hand: palm origin, approach axis and fingertips (object frame).
struct Footprint {
    origin: Point3<f64>,
    approach: Vector3<f64>,
    tips: Vec<Point3<f64>>,
}

/// Two footprints this close (m) are the same configuration.
const SAME_PLACE: f64 = 0.003;

impl Footprint {
    fn of(hand: &HandModel, c: &Candidate) -> Footprint {
        let poses = hand.poses(&c.q);
        Footprint {
            origin: Point3::from(c.pose.translation.vector),
            approach: c.pose.rotation * hand.approach.into_inner(),
            tips: (0..hand.tips.len()).map(|t| c.pose * hand.tip_position(&poses, t)).collect(),
        }
    }

    /// The same palm place and approach, and every fingertip where one of the other's is
    /// (whichever finger it is).
    fn same(&self, o: &Footprint) -> bool {
        (self.origin - o.origin).norm() < SAME_PLACE
            && self.approach.dot(&o.approach) > 0.995
            && self.tips.iter().all(|p| o.tips.iter().any(|q| (p - q).norm() < SAME_PLACE))
    }
}

/// A finger group with contacts under an assignment, and its (slot, contact) pairs.
type GroupPlan = (usize, Vec<(usize, usize)>);

/// Assignments kept per facing palm pose (the best-fitting ones).
const FACING_PER_POSE: usize = 2;

/// Candidates polished by ICP, and its rounds.
const ICP_CANDIDATES: usize = 48;
const ICP_ROUNDS: usize = 4;

/// ICP between a candidate's palm pose and the workspace samples of its fingers: each round
/// puts every finger group with contacts on its sample nearest its targets at the current
/// pose, then refits the pose to those samples. Keeps the best-scoring round.
fn icp(scene: &Scene, ctx: &HandContext, contacts: &[usize], c: &mut Candidate) {
    let hand = ctx.hand;
    let targets: Vec<Point3<f64>> = c.tips.iter().zip(contacts).map(|(&t, &i)| rigid::target_centre(scene, hand, t, i)).collect();
    let normals: Vec<Vector3<f64>> = contacts.iter().map(|&i| scene.normals[i]).collect();
    let look = looking(hand, &targets, &normals, &inward(&targets, &normals));
    let slots: Vec<(usize, usize)> = c.tips.iter().map(|&t| slot_of(hand, t)).collect();
    let mut pose = c.pose;
    for _ in 0..ICP_ROUNDS {
        let local: Vec<Point3<f64>> = targets.iter().map(|t| pose.inverse() * t).collect();
        let mut q = hand.rest.clone();
        let mut from = vec![Point3::origin(); targets.len()];
        let mut pads = vec![None; targets.len()];
        for g in 0..hand.groups.len() {
            let mine: Vec<usize> = (0..targets.len()).filter(|&k| slots[k].0 == g).collect();
            if mine.is_empty() {
                continue;
            }
            let mine_slots: Vec<usize> = mine.iter().map(|&k| slots[k].1).collect();
            let mine_local: Vec<Point3<f64>> = mine.iter().map(|&k| local[k]).collect();
            let best = &ctx.workspace.groups[g][ctx.workspace.nearest(g, &mine_slots, &mine_local).0];
            for &v in &hand.groups[g].vars {
                q[v] = best.q[v];
            }
            for &k in &mine {
                from[k] = best.tips[slots[k].1];
                pads[k] = best.pads[slots[k].1];
            }
        }
        pose = fit(hand, &from, &pads, &targets, &normals, &look);
        let score = rms(&from, &pose, &targets) + penalties(scene, hand, &c.tips, &slots, &pose, &q, &look);
        if score < c.score {
            c.pose = pose;
            c.q = q;
            c.score = score;
        }
    }
}

/// The finger group holding tip `t`, and the tip's slot in it.
fn slot_of(hand: &HandModel, t: usize) -> (usize, usize) {
    hand.groups.iter().enumerate().find_map(|(g, group)| group.tips.iter().position(|&x| x == t).map(|s| (g, s))).unwrap()
}

/// Room a free fingertip of a placed group wants from the surface (m).
const FREE_ROOM: f64 = 0.01;

/// Tries at most per configuration (a fitted sample combination, or a facing palm pose's).
const TRIES_PER_SOURCE: usize = 2;

/// Does a collision sphere of a finger group with a contact have its centre inside the object?
fn fingers_start_inside(scene: &Scene, ctx: &HandContext, c: &Candidate, world: &[Isometry3<f64>]) -> bool {
    let hand = ctx.hand;
    (0..hand.groups.len())
        .filter(|&g| hand.groups[g].tips.iter().any(|t| c.tips.contains(t)))
        .any(|g| rigid::group_starts_inside(scene, ctx, g, world))
}

/// The generator's placement with the contacts fixed: each finger group on contacts solves its
/// IK onto them (the group with most contacts first, allowed the palm shift), the others go
/// idle, and the whole hand is judged.
fn place(
    scene: &Scene,
    ctx: &HandContext,
    label: &LabelParams,
    contacts: &[usize],
    c: Candidate,
    stats: &mut Stats,
    rng: &mut impl Rng,
) -> Option<Seat> {
    let hand = ctx.hand;
    let tol = label.penetration_tolerance;
    let mut partial = Partial { palm_pose: c.pose, q: c.q, contacts: Vec::new() };
    let mut groups: Vec<(usize, Vec<TipTarget>)> = (0..hand.groups.len())
        .map(|g| {
            let targets = c
                .tips
                .iter()
                .zip(contacts)
                .filter(|(t, _)| hand.groups[g].tips.contains(t))
                .map(|(&t, &i)| (t, i, rigid::target_centre(scene, hand, t, i)))
                .collect();
            (g, targets)
        })
        .collect();
    groups.sort_by_key(|(g, targets)| (std::cmp::Reverse(targets.len()), *g));
    // The palm was fitted to every contact: shifting it for the first finger would pull the
    // others off theirs, so only a hand whose contacts are all on one finger group shifts.
    let may_shift = groups.iter().filter(|(_, t)| !t.is_empty()).count() == 1;
    let mut idle = Vec::new();
    for (g, targets) in &groups {
        if targets.is_empty() {
            partial.q = rigid::idle_configuration(scene, hand, ctx, *g, &partial.palm_pose, &partial.q, tol)?;
            idle.push(*g);
        } else if !place_group(scene, ctx, label, *g, targets, may_shift, &mut partial, stats, rng) {
            return None;
        }
    }
    // Idle fingers went after every shift of the palm (groups with contacts come first), but
    // one may still touch a finger placed later in the list: judge them again.
    for &g in &idle {
        if !rigid::idle_clear(scene, hand, ctx, g, &partial.palm_pose, &partial.q, tol) {
            return None;
        }
    }
    if !pads_face(scene, hand, &partial) {
        return None;
    }
    let (_, penetration) = rigid::judge(scene, ctx, label, Some(contacts.len()), &partial, stats)?;
    let tips = partial.contacts.iter().map(|c| c.tip).collect::<Vec<_>>();
    // Contacts went in by group; the seat lists the tip of each input contact.
    let tips: Vec<usize> = contacts.iter().map(|&i| tips[partial.contacts.iter().position(|c| c.point == i).unwrap()]).collect();
    Some(Seat { palm_pose: partial.palm_pose, q: partial.q, tips, penetration })
}

/// Finger group `g` onto its `targets` from the candidate's sample, else (as the generator
/// tries several candidates per finger) from the group's workspace samples nearest its
/// targets at the current palm pose that do not start inside the object. The palm may shift
/// with the first group when `may_shift`.
#[allow(clippy::too_many_arguments)]
fn place_group(
    scene: &Scene,
    ctx: &HandContext,
    label: &LabelParams,
    g: usize,
    targets: &[TipTarget],
    may_shift: bool,
    partial: &mut Partial,
    stats: &mut Stats,
    rng: &mut impl Rng,
) -> bool {
    if rigid::seat_group(scene, ctx, label, g, targets, partial.q.clone(), may_shift, partial, stats, rng) {
        return true;
    }
    let hand = ctx.hand;
    let group = &hand.groups[g];
    let samples = &ctx.workspace.groups[g];
    let inverse = partial.palm_pose.inverse();
    let slots: Vec<(usize, Point3<f64>)> =
        targets.iter().map(|&(t, _, centre)| (group.tips.iter().position(|&x| x == t).unwrap(), inverse * centre)).collect();
    let miss = |s: &rigid::Sample| slots.iter().map(|(slot, local)| (s.tips[*slot] - local).norm_squared()).sum::<f64>();
    let mut order: Vec<usize> = (0..samples.len()).collect();
    order.sort_by(|&a, &b| miss(&samples[a]).total_cmp(&miss(&samples[b])).then(a.cmp(&b)));
    let mut tried = 0;
    for k in order {
        if tried == label.candidates_per_group {
            break;
        }
        let mut q0 = partial.q.clone();
        for &v in &group.vars {
            q0[v] = samples[k].q[v];
        }
        if q0 == partial.q {
            continue;
        }
        if rigid::group_starts_inside(scene, ctx, g, &rigid::world_of(hand, &partial.palm_pose, &q0)) {
            continue;
        }
        tried += 1;
        if rigid::seat_group(scene, ctx, label, g, targets, q0, may_shift, partial, stats, rng) {
            return true;
        }
    }
    false
}

/// Flat pads push only on surfaces facing them: each pad within its cone of its contact's
/// inward normal, as the generator asks of the contacts it makes.
fn pads_face(scene: &Scene, hand: &HandModel, partial: &Partial) -> bool {
    let poses = hand.poses(&partial.q);
    partial.contacts.iter().all(|c| match hand.tips[c.tip].pad {
        Some((n, cos_cone)) => {
            (partial.palm_pose.rotation * (poses[hand.tips[c.tip].link].rotation * n.into_inner())).dot(&scene.normals[c.point]) >= cos_cone
        }
        None => true,
    })
}

/// *Fitted* candidate palm poses for one assignment (`tips[k]` on `contacts[k]`): the rest
/// pose and `params.combinations` random combinations of workspace samples, each fitted onto
/// the contacts (flat pads turned onto the contact normals), and with one or two contacts
/// turned about the axis they leave free. `source` numbers the combinations from
/// `first_source` on.
fn fits(
    scene: &Scene,
    ctx: &HandContext,
    contacts: &[usize],
    tips: &[usize],
    params: &SeatParams,
    first_source: usize,
    rng: &mut impl Rng,
) -> Vec<Candidate> {
    let hand = ctx.hand;
    let targets: Vec<Point3<f64>> = tips.iter().zip(contacts).map(|(&t, &i)| rigid::target_centre(scene, hand, t, i)).collect();
    let normals: Vec<Vector3<f64>> = contacts.iter().map(|&i| scene.normals[i]).collect();
    let into = inward(&targets, &normals);
    let slots: Vec<(usize, usize)> = tips.iter().map(|&t| slot_of(hand, t)).collect();
    let look = looking(hand, &targets, &normals, &into);
    // Tips of the placed groups without a contact: they must end up clear of the object.
    let free: Vec<usize> =
        (0..hand.tips.len()).filter(|t| !tips.contains(t) && slots.iter().any(|s| hand.groups[s.0].tips.contains(t))).collect();
    let candidate = |pose: Isometry3<f64>, q: Vec<f64>, err: f64, source: usize| {
        // A palm that looks away from where the generator's would reaches round the object.
        let facing = (pose.rotation * hand.approach.into_inner()).dot(&look);
        let poses = if free.is_empty() { Vec::new() } else { hand.poses(&q) };
        // Free tips want a centimetre of room (a gripper's other jaw, open wide enough).
        let cramped: f64 = free
            .iter()
            .map(|&t| (FREE_ROOM + hand.tips[t].radius - scene.signed_distance(&(pose * hand.tip_position(&poses, t)))).max(0.0))
            .sum();
        Candidate { pose, q, tips: tips.to_vec(), score: err + 0.02 * (1.0 - facing) + 2.0 * cramped, source }
    };
    let mut out = Vec::new();

    // Fitted.
    let rest = hand.poses(&hand.rest);
    let rest_pads: Vec<Option<Vector3<f64>>> =
        tips.iter().map(|&t| hand.tips[t].pad.map(|(n, _)| rest[hand.tips[t].link].rotation * n.into_inner())).collect();
    let mut combos = vec![(hand.rest.clone(), tips.iter().map(|&t| hand.tip_position(&rest, t)).collect::<Vec<_>>(), rest_pads)];
    for _ in 0..params.combinations {
        let mut q = hand.rest.clone();
        let mut chosen: Vec<Option<usize>> = vec![None; hand.groups.len()];
        for &(g, _) in &slots {
            let samples = &ctx.workspace.groups[g];
            let k = *chosen[g].get_or_insert_with(|| rng.random_range(0..samples.len()));
            for &v in &hand.groups[g].vars {
                q[v] = samples[k].q[v];
            }
        }
        let sample = |g: usize| &ctx.workspace.groups[g][chosen[g].unwrap()];
        let from = slots.iter().map(|&(g, s)| sample(g).tips[s]).collect();
        let pads = slots.iter().map(|&(g, s)| sample(g).pads[s]).collect();
        combos.push((q, from, pads));
    }
    for chosen in matched(ctx, &slots, &targets, params.matched) {
        let mut q = hand.rest.clone();
        for &(g, k) in &chosen {
            for &v in &hand.groups[g].vars {
                q[v] = ctx.workspace.groups[g][k].q[v];
            }
        }
        let sample = |g: usize| &ctx.workspace.groups[g][chosen.iter().find(|c| c.0 == g).unwrap().1];
        let from = slots.iter().map(|&(g, s)| sample(g).tips[s]).collect();
        let pads = slots.iter().map(|&(g, s)| sample(g).pads[s]).collect();
        combos.push((q, from, pads));
    }
    for (source, (q, from, pads)) in combos.into_iter().enumerate() {
        let base = fit(hand, &from, &pads, &targets, &normals, &look);
        for turn in turned(&base, &targets, &normals, params.turns) {
            for pose in tilted(&turn, &targets, &normals, params.tilts) {
                out.push(candidate(pose, q.clone(), rms(&from, &pose, &targets), first_source + source));
            }
        }
    }

    out
}

/// *Facing* candidate palm poses, the generator's own start: the palm looking at the contacts
/// from `params.views` directions, from two distances in the hand's backoff range (its middle
/// and its far end), rolled `params.turns` ways; under every
/// assignment, each finger group on its workspace sample nearest its contacts there. `source`
/// numbers the poses from `first_source` on.
fn facing(
    scene: &Scene,
    ctx: &HandContext,
    contacts: &[usize],
    assignments: &[Vec<usize>],
    params: &SeatParams,
    first_source: usize,
) -> Vec<Candidate> {
    let hand = ctx.hand;
    let points: Vec<Point3<f64>> = contacts.iter().map(|&i| scene.points[i]).collect();
    let normals: Vec<Vector3<f64>> = contacts.iter().map(|&i| scene.normals[i]).collect();
    let into = inward(&points, &normals);
    let look = looking(hand, &points, &normals, &into);
    let centre = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64);
    // The generator's palm looks at a surface point near the contacts from its backoff
    // distance, along a normal there give or take 30 degrees: seen from the contacts, its
    // approach axis points at them from almost any side. So: the inward direction, then
    // directions spread over the sphere (a Fibonacci lattice), none from behind the contacts.
    let mut views = vec![into];
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..params.views {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / params.views as f64;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let v = Vector3::new(r * (golden * i as f64).cos(), r * (golden * i as f64).sin(), z);
        if v.dot(&into) > -0.2 {
            views.push(v);
        }
    }
    let turns = params.turns.max(1);
    let [near, far] = hand.backoff;
    // Per assignment, its finger groups with contacts and their (slot, contact) pairs.
    let plans: Vec<(&Vec<usize>, Vec<GroupPlan>)> = assignments
        .iter()
        .map(|tips| {
            let slots: Vec<(usize, usize)> = tips.iter().map(|&t| slot_of(hand, t)).collect();
            let groups = (0..hand.groups.len())
                .map(|g| (g, (0..tips.len()).filter(|&k| slots[k].0 == g).map(|k| (slots[k].1, k)).collect::<Vec<_>>()))
                .filter(|(_, mine)| !mine.is_empty())
                .collect();
            (tips, groups)
        })
        .collect();
    let mut out = Vec::new();
    let mut source = first_source;
    for view in views {
        let view_unit = Unit::new_normalize(view);
        for back in [(near + far) / 2.0, far] {
            // The palm starts outside the object.
            if scene.signed_distance(&(centre - view * back)) < 0.0 {
                continue;
            }
            for j in 0..turns {
                let roll = j as f64 * std::f64::consts::TAU / turns as f64;
                let pose = rigid::palm::facing(&hand.approach, &view_unit, roll, centre - view * back);
                let inverse = pose.inverse();
                // Each tip's target centre at each contact, palm frame.
                let local: Vec<Vec<Point3<f64>>> = (0..hand.tips.len())
                    .map(|t| contacts.iter().map(|&i| inverse * rigid::target_centre(scene, hand, t, i)).collect())
                    .collect();
                // A finger group of one tip: its best sample for each contact, shared by every
                // assignment that puts that tip there.
                let mut single: Vec<Vec<Option<(usize, f64)>>> = vec![vec![None; contacts.len()]; hand.tips.len()];
                let mut scored: Vec<(f64, usize, Vec<usize>)> = Vec::with_capacity(assignments.len());
                for (a, (tips, by_group)) in plans.iter().enumerate() {
                    let mut err = 0.0;
                    let mut chosen = Vec::with_capacity(by_group.len());
                    for (g, mine) in by_group {
                        let nearest = || {
                            let slots: Vec<usize> = mine.iter().map(|&(slot, _)| slot).collect();
                            let at: Vec<Point3<f64>> = mine.iter().map(|&(_, k)| local[tips[k]][k]).collect();
                            ctx.workspace.nearest(*g, &slots, &at)
                        };
                        let (k_best, m) = if mine.len() == 1 && hand.groups[*g].tips.len() == 1 {
                            *single[tips[mine[0].1]][mine[0].1].get_or_insert_with(nearest)
                        } else {
                            nearest()
                        };
                        err += m;
                        chosen.push(k_best);
                    }
                    scored.push(((err / tips.len() as f64).sqrt(), a, chosen));
                }
                // Only the best-fitting assignments of a pose are worth a try there.
                scored.sort_by(|a, b| a.0.total_cmp(&b.0));
                for (err, a, chosen) in scored.into_iter().take(FACING_PER_POSE) {
                    let tips = &assignments[a];
                    let mut q = hand.rest.clone();
                    for ((g, _), &k_best) in plans[a].1.iter().zip(&chosen) {
                        for &v in &hand.groups[*g].vars {
                            q[v] = ctx.workspace.groups[*g][k_best].q[v];
                        }
                    }
                    let slots: Vec<(usize, usize)> = tips.iter().map(|&t| slot_of(hand, t)).collect();
                    let score = err + penalties(scene, hand, tips, &slots, &pose, &q, &look);
                    out.push(Candidate { pose, q, tips: tips.clone(), score, source });
                }
                source += 1;
            }
        }
    }
    out
}

/// What a candidate's fit error does not see (m): a palm looking away from where the
/// generator's would (it reaches round the object), and free tips of a group with contacts
/// that lack a centimetre of room (a gripper's other jaw, open too little).
fn penalties(
    scene: &Scene,
    hand: &HandModel,
    tips: &[usize],
    slots: &[(usize, usize)],
    pose: &Isometry3<f64>,
    q: &[f64],
    look: &Vector3<f64>,
) -> f64 {
    let facing = (pose.rotation * hand.approach.into_inner()).dot(look);
    let free: Vec<usize> =
        (0..hand.tips.len()).filter(|t| !tips.contains(t) && slots.iter().any(|s| hand.groups[s.0].tips.contains(t))).collect();
    let cramped: f64 = if free.is_empty() {
        0.0
    } else {
        let poses = hand.poses(q);
        free.iter()
            .map(|&t| (FREE_ROOM + hand.tips[t].radius - scene.signed_distance(&(pose * hand.tip_position(&poses, t)))).max(0.0))
            .sum()
    };
    0.02 * (1.0 - facing) + 2.0 * cramped
}

/// Root mean square distance of `from` (palm frame) at `pose` from `to`.
fn rms(from: &[Point3<f64>], pose: &Isometry3<f64>, to: &[Point3<f64>]) -> f64 {
    (from.iter().zip(to).map(|(f, t)| (pose * f - t).norm_squared()).sum::<f64>() / from.len() as f64).sqrt()
}

/// Which way the palm should look: along the contacts' mean inward normal when they roughly
/// agree; else (opposed contacts, as a gripper's) from the contacts towards the centre of
/// mass, across the line between them.
fn inward(targets: &[Point3<f64>], normals: &[Vector3<f64>]) -> Vector3<f64> {
    let mean = normals.iter().sum::<Vector3<f64>>() / normals.len() as f64;
    if mean.norm() > 0.3 {
        return mean.normalize();
    }
    let centroid = targets.iter().map(|p| p.coords).sum::<Vector3<f64>>() / targets.len() as f64;
    let mut towards = -centroid;
    if targets.len() == 2 {
        let axis = (targets[1] - targets[0]).normalize();
        towards -= axis * towards.dot(&axis);
    }
    if towards.norm() > 1e-6 {
        towards.normalize()
    } else {
        // Through the centre of mass: any direction across the contacts.
        let (t1, _) = rigid::forces::tangent_basis(&(targets[targets.len() - 1] - targets[0] + normals[0] * 1e-9).normalize());
        t1
    }
}

/// Beam width of [`matched`].
const MATCH_BEAM: usize = 32;

/// Up to `keep` combinations of workspace samples (finger group -> sample) whose fingertips
/// are spaced as `targets` are: every pairwise distance between the fingertips on contacts
/// matches the distance between their targets (least squares). Distances do not depend on the
/// palm pose, so these are the combinations a palm pose can fit, which random draws rarely hit
/// with three or four fingers. A beam search: the first two groups with contacts jointly (every
/// pair of samples), then one group at a time. Nothing with fewer than two contacts (no
/// distance to match).
fn matched(ctx: &HandContext, slots: &[(usize, usize)], targets: &[Point3<f64>], keep: usize) -> Vec<Vec<(usize, usize)>> {
    if targets.len() < 2 || keep == 0 {
        return Vec::new();
    }
    let mut order: Vec<usize> = slots.iter().map(|s| s.0).collect();
    order.sort_unstable();
    order.dedup();
    // Per contact, its fingertip in every sample of its group (contiguous: the loops below
    // run over every sample pair).
    let tips: Vec<Vec<Point3<f64>>> =
        slots.iter().map(|&(g, slot)| ctx.workspace.groups[g].iter().map(|s| s.tips[slot]).collect()).collect();
    let want = |k: usize, k2: usize| (targets[k] - targets[k2]).norm();
    let miss = |a: &Point3<f64>, b: &Point3<f64>, d: f64| ((a - b).norm() - d).powi(2);
    let on = |g: usize| -> Vec<usize> { (0..slots.len()).filter(|&k| slots[k].0 == g).collect() };
    // Per sample of a group: the mismatch among its own contacts (a gripper's two jaws).
    let own = |g: usize| -> Vec<f64> {
        let mine = on(g);
        (0..ctx.workspace.groups[g].len())
            .map(|i| {
                let mut c = 0.0;
                for (a, &k) in mine.iter().enumerate() {
                    for &k2 in &mine[a + 1..] {
                        c += miss(&tips[k][i], &tips[k2][i], want(k, k2));
                    }
                }
                c
            })
            .collect()
    };
    let width = MATCH_BEAM.max(keep);
    let first = own(order[0]);
    let mut beam: Vec<(f64, Vec<usize>)> = if order.len() == 1 {
        let mut top = Cheapest::new(width);
        for (i, &c) in first.iter().enumerate() {
            top.offer(c, (i, 0));
        }
        top.sorted().into_iter().map(|(c, (i, _))| (c, vec![i])).collect()
    } else {
        let second = own(order[1]);
        let pairs: Vec<(usize, usize, f64)> =
            on(order[0]).into_iter().flat_map(|k| on(order[1]).into_iter().map(move |k2| (k, k2, want(k, k2)))).collect();
        let mut top = Cheapest::new(width);
        // Tens of thousands of pairs: most are dropped as soon as their partial cost passes
        // the worst kept one.
        let mut worst = top.worst();
        if let [(k, k2, d)] = pairs[..] {
            if first.iter().chain(&second).all(|&c| c == 0.0) {
                // One contact on each group (most hands): the cost is one distance's miss,
                // and the workspace keeps every pair of samples sorted by that distance.
                if let Some(near) = ctx.workspace.spaced(slots[k], slots[k2], d, width) {
                    for s in near {
                        top.offer((s.distance - d).powi(2), (s.i as usize, s.j as usize));
                    }
                    worst = f64::NEG_INFINITY;
                }
            }
        }
        for (i, &c0) in first.iter().enumerate() {
            if c0 > worst {
                continue;
            }
            for (j, &c1) in second.iter().enumerate() {
                let mut c = c0 + c1;
                for &(k, k2, d) in &pairs {
                    if c > worst {
                        break;
                    }
                    c += miss(&tips[k][i], &tips[k2][j], d);
                }
                if c <= worst {
                    top.offer(c, (i, j));
                    worst = top.worst();
                }
            }
        }
        top.sorted().into_iter().map(|(c, (i, j))| (c, vec![i, j])).collect()
    };
    for depth in 2..order.len() {
        let g = order[depth];
        let cost = own(g);
        let mine = on(g);
        let mut top = Cheapest::new(width);
        let mut worst = top.worst();
        for (b, (c, chosen)) in beam.iter().enumerate() {
            // The fingertips already chosen, on their contacts, and the distance each of this
            // group's contacts wants from them.
            let mut fixed: Vec<(usize, Point3<f64>, f64)> = Vec::new();
            for (&h, &i) in order[..depth].iter().zip(chosen) {
                for k2 in on(h) {
                    fixed.extend(mine.iter().map(|&k| (k, tips[k2][i], want(k, k2))));
                }
            }
            for (i, own_cost) in cost.iter().enumerate() {
                let mut total = c + own_cost;
                for (k, p, d) in &fixed {
                    if total > worst {
                        break;
                    }
                    total += miss(&tips[*k][i], p, *d);
                }
                if total <= worst {
                    top.offer(total, (b, i));
                    worst = top.worst();
                }
            }
        }
        beam = top
            .sorted()
            .into_iter()
            .map(|(c, (b, i))| {
                let mut chosen = beam[b].1.clone();
                chosen.push(i);
                (c, chosen)
            })
            .collect();
    }
    beam.into_iter().take(keep).map(|(_, chosen)| order.iter().copied().zip(chosen).collect()).collect()
}

/// The `width` cheapest of the (cost, choice) pairs offered, ties broken by the choice (so
/// the result does not depend on the order of offers): a bounded max-heap, so that most of the
/// tens of thousands of offers cost one comparison.
struct Cheapest {
    width: usize,
    heap: std::collections::BinaryHeap<Offer>,
}

#[derive(PartialEq)]
struct Offer(f64, (usize, usize));

impl Eq for Offer {}

impl PartialOrd for Offer {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

impl Ord for Offer {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0).then(self.1.cmp(&o.1))
    }
}

impl Cheapest {
    fn new(width: usize) -> Cheapest {
        Cheapest { width, heap: std::collections::BinaryHeap::with_capacity(width + 1) }
    }

    /// The cost an offer must not exceed to be kept (infinite until `width` are kept).
    fn worst(&self) -> f64 {
        if self.heap.len() < self.width {
            f64::INFINITY
        } else {
            self.heap.peek().map_or(f64::INFINITY, |o| o.0)
        }
    }

    fn offer(&mut self, cost: f64, choice: (usize, usize)) {
        let offer = Offer(cost, choice);
        if self.heap.len() < self.width {
            self.heap.push(offer);
        } else if self.heap.peek().is_some_and(|worst| offer < *worst) {
            self.heap.pop();
            self.heap.push(offer);
        }
    }

    /// Cheapest first.
    fn sorted(self) -> Vec<(f64, (usize, usize))> {
        self.heap.into_sorted_vec().into_iter().map(|Offer(c, x)| (c, x)).collect()
    }
}

/// Where the generator's palm would look for these contacts: along their inward direction for
/// hands that approach along a normal; across it, towards the centre of mass, for grippers
/// that put a pad on the contact (their approach axis runs along the pads).
fn looking(hand: &HandModel, targets: &[Point3<f64>], normals: &[Vector3<f64>], into: &Vector3<f64>) -> Vector3<f64> {
    if hand.palm_sampling != crate::hand::spec::PalmSampling::Pad {
        return *into;
    }
    let centroid = targets.iter().map(|p| p.coords).sum::<Vector3<f64>>() / targets.len() as f64;
    let mut towards = -centroid;
    for n in normals {
        towards -= n * towards.dot(n);
    }
    if towards.norm() > 1e-9 {
        towards.normalize()
    } else {
        *into
    }
}

/// The palm pose putting fingertips `from` (palm frame) on `to`, each flat pad (`pads`, palm
/// frame) turned onto its contact's inward normal, and anchored behind them: the palm origin
/// as far from them as the fingertips are from it, back along `into` (where the palm looks),
/// its approach axis pointing along `into`. Three or more contacts, or pads, decide mostly by themselves.
fn fit(
    hand: &HandModel,
    from: &[Point3<f64>],
    pads: &[Option<Vector3<f64>>],
    to: &[Point3<f64>],
    normals: &[Vector3<f64>],
    into: &Vector3<f64>,
) -> Isometry3<f64> {
    let mut f = from.to_vec();
    let mut t = to.to_vec();
    let mut w = vec![1.0; from.len()];
    // A pad's direction as a second point a pad's length ahead of the tip.
    const PAD_LEVER: f64 = 0.03;
    for k in 0..from.len() {
        if let Some(pad) = pads[k] {
            f.push(from[k] + pad * PAD_LEVER);
            t.push(to[k] + normals[k] * PAD_LEVER);
            w.push(1.0);
        }
    }
    let centroid = Point3::from(from.iter().map(|p| p.coords).sum::<Vector3<f64>>() / from.len() as f64);
    let reach = centroid.coords.norm().max(1e-3);
    let to_centroid = Point3::from(to.iter().map(|p| p.coords).sum::<Vector3<f64>>() / to.len() as f64);
    let anchor = if from.len() >= 3 || pads.iter().any(Option::is_some) { 0.05 } else { 0.5 };
    f.push(Point3::origin());
    t.push(to_centroid - into * reach);
    w.push(anchor);
    f.push(Point3::from(hand.approach.into_inner() * reach));
    t.push(to_centroid);
    w.push(anchor / 2.0);
    kabsch(&f, &t, &w)
}

/// `pose`, and with one or two contacts `turns - 1` more turned about the axis they leave
/// free (one contact: its normal; two: the line through them), evenly.
fn turned(pose: &Isometry3<f64>, targets: &[Point3<f64>], normals: &[Vector3<f64>], turns: usize) -> Vec<Isometry3<f64>> {
    let (centre, axis) = match targets.len() {
        1 => (targets[0], normals[0]),
        2 if (targets[1] - targets[0]).norm() > 1e-9 => {
            (Point3::from((targets[0].coords + targets[1].coords) / 2.0), targets[1] - targets[0])
        }
        _ => return vec![*pose],
    };
    let axis = Unit::new_normalize(axis);
    (0..turns.max(1))
        .map(|j| {
            let r = UnitQuaternion::from_axis_angle(&axis, j as f64 * std::f64::consts::TAU / turns.max(1) as f64);
            Translation3::from(centre.coords) * r * Translation3::from(-centre.coords) * pose
        })
        .collect()
}

/// Largest tilt of [`tilted`] (rad): inside the default 40-degree pad cone.
const MAX_TILT: f64 = 0.52;

/// `pose`, and with one contact `4 * tilts` more tipped about the contact over the normal's
/// two tangent axes, both ways, by up to [`MAX_TILT`]: a single fingertip may touch at an
/// angle (a gripper's jaw reaching round a small object), which turns about the normal alone
/// never give.
fn tilted(pose: &Isometry3<f64>, targets: &[Point3<f64>], normals: &[Vector3<f64>], tilts: usize) -> Vec<Isometry3<f64>> {
    let mut out = vec![*pose];
    if targets.len() != 1 || tilts == 0 {
        return out;
    }
    let (t1, t2) = rigid::forces::tangent_basis(&normals[0]);
    let centre = targets[0].coords;
    for k in 1..=tilts {
        let angle = MAX_TILT * k as f64 / tilts as f64;
        for axis in [t1, t2, -t1, -t2] {
            let r = UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), angle);
            out.push(Translation3::from(centre) * r * Translation3::from(-centre) * pose);
        }
    }
    out
}

/// Every injective assignment of `k` contacts to `t` fingertips.
pub(crate) fn assignments(k: usize, t: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut current = Vec::new();
    fn go(k: usize, t: usize, current: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if current.len() == k {
            out.push(current.clone());
            return;
        }
        for tip in 0..t {
            if !current.contains(&tip) {
                current.push(tip);
                go(k, t, current, out);
                current.pop();
            }
        }
    }
    go(k, t, &mut current, &mut out);
    out
}
