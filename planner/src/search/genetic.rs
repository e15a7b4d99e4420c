//! The report's genetic algorithm over several unknowns (section 4.1): decimal
//! chromosomes, tournament, crossover and mutation, seeded for reproducible searches.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::search::shot::{Candidate, ShootingProblem, Shot};

/// Settings of the genetic algorithm (report section 4.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaParams {
    /// Chromosomes per generation (report: 48).
    pub population: usize,
    /// Chromosomes kept after the tournament (report: 24).
    pub keep: usize,
    /// Decimal digits of each gene's magnitude (report: five decimal places); each
    /// gene also has one sign digit.
    pub digits: usize,
    /// Largest number of generations.
    pub generations: usize,
    /// Stop after this many generations without a better best fitness.
    pub stall_generations: usize,
    /// Seed of the random generator (ChaCha8), for reproducible searches.
    pub seed: u64,
}

impl Default for GaParams {
    fn default() -> Self {
        GaParams {
            population: 48,
            keep: 24,
            digits: 5,
            generations: 40,
            stall_generations: 10,
            seed: 1,
        }
    }
}

/// One chromosome: per gene a sign digit then `digits` magnitude digits.
#[derive(Clone, Debug, PartialEq)]
struct Chromosome {
    digits: Vec<u8>,
    fitness: f64,
    shot: Option<Shot>,
}

fn decode(ch: &[u8], bounds: &[(f64, f64)], digits: usize) -> Vec<f64> {
    bounds
        .iter()
        .enumerate()
        .map(|(g, &(lo, hi))| {
            let seg = &ch[g * (digits + 1)..(g + 1) * (digits + 1)];
            let sign = if seg[0] < 5 { 1.0 } else { -1.0 };
            // magnitude 0.d1d2…dD scaled so that all nines reach the bound
            let mut frac = 0.0;
            let mut scale = 0.1;
            for &d in &seg[1..] {
                frac += f64::from(d) * scale;
                scale *= 0.1;
            }
            let frac = frac / (1.0 - scale * 10.0);
            let mid = 0.5 * (lo + hi);
            let half = 0.5 * (hi - lo);
            (mid + sign * frac.min(1.0) * half).clamp(lo, hi)
        })
        .collect()
}

/// Ranks by the report's tournament: two random members of the pool meet, the costlier
/// takes the last free place of the ranking and leaves the pool, the other goes back.
fn tournament(pop: &mut Vec<Chromosome>, rng: &mut ChaCha8Rng) {
    let n = pop.len();
    let mut pool: Vec<usize> = (0..n).collect();
    let mut ranking = vec![0usize; n];
    let mut place = n;
    while pool.len() > 1 {
        let i = rng.random_range(0..pool.len());
        let mut j = rng.random_range(0..pool.len() - 1);
        if j >= i {
            j += 1;
        }
        let (a, b) = (pool[i], pool[j]);
        let loser_slot = if pop[a].fitness > pop[b].fitness {
            i
        } else {
            j
        };
        place -= 1;
        ranking[place] = pool[loser_slot];
        pool.swap_remove(loser_slot);
    }
    if let Some(&w) = pool.first() {
        ranking[0] = w;
    }
    let old = std::mem::take(pop);
    let mut slots: Vec<Option<Chromosome>> = old.into_iter().map(Some).collect();
    for r in ranking {
        if let Some(c) = slots[r].take() {
            pop.push(c);
        }
    }
}

/// The digits of a chromosome whose decoding is closest to `p` (inverse of `decode`).
fn encode(p: &[f64], bounds: &[(f64, f64)], digits: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(bounds.len() * (digits + 1));
    let full = 1.0 - 0.1f64.powi(i32::try_from(digits).unwrap_or(i32::MAX));
    for (x, &(lo, hi)) in p.iter().zip(bounds) {
        let mid = 0.5 * (lo + hi);
        let half = 0.5 * (hi - lo);
        let r = if half > 0.0 { (x - mid) / half } else { 0.0 };
        out.push(if r < 0.0 { 5 } else { 0 });
        let mut frac = (r.abs().min(1.0) * full).clamp(0.0, full);
        for _ in 0..digits {
            frac *= 10.0;
            let d = (frac.floor() as u8).min(9);
            out.push(d);
            frac -= f64::from(d);
        }
    }
    out
}

/// Runs the genetic algorithm and returns the final population, best first by the
/// tournament (each with its unknowns, fitness and shot). Also returns the generations run.
pub fn genetic(prob: &mut dyn ShootingProblem, ga: &GaParams) -> (Vec<Candidate>, usize) {
    genetic_seeded(prob, ga, &[])
}

/// [`genetic`] with some members of the first population set to given unknowns (an
/// analytic guess), the rest random.
pub fn genetic_seeded(
    prob: &mut dyn ShootingProblem,
    ga: &GaParams,
    seeds: &[Vec<f64>],
) -> (Vec<Candidate>, usize) {
    let bounds = prob.bounds().to_vec();
    let genes = bounds.len();
    let len = genes * (ga.digits + 1);
    let pop_n = ga.population.max(2);
    let keep = ga.keep.clamp(1, pop_n);
    let mut rng = ChaCha8Rng::seed_from_u64(ga.seed);
    let eval = |digits: Vec<u8>, prob: &mut dyn ShootingProblem| {
        let p = decode(&digits, &bounds, ga.digits);
        let shot = prob.shoot(&p);
        Chromosome {
            digits,
            fitness: if shot.fitness.is_finite() {
                shot.fitness
            } else {
                f64::MAX
            },
            shot: Some(shot),
        }
    };
    let mut pop: Vec<Chromosome> = (0..pop_n)
        .map(|i| {
            let d: Vec<u8> = (0..len).map(|_| rng.random_range(0..10u8)).collect();
            match seeds.get(i) {
                Some(p) if p.len() == genes => eval(encode(p, &bounds, ga.digits), prob),
                _ => eval(d, prob),
            }
        })
        .collect();
    let mut best = f64::MAX;
    let mut stall = 0;
    let mut gens = 0;
    for _ in 0..ga.generations {
        gens += 1;
        tournament(&mut pop, &mut rng);
        pop.truncate(keep);
        if pop
            .first()
            .and_then(|c| c.shot.as_ref())
            .is_some_and(|s| prob.good_enough(s))
        {
            break;
        }
        let b = pop.iter().map(|c| c.fitness).fold(f64::MAX, f64::min);
        if b < best * (1.0 - 1e-9) {
            best = b;
            stall = 0;
        } else {
            stall += 1;
            if stall >= ga.stall_generations {
                break;
            }
        }
        let mut children = Vec::with_capacity(pop_n - keep);
        let mut i = 0;
        while children.len() < pop_n - keep {
            let pa = &pop[i % keep].digits;
            let pb = &pop[(i + 1) % keep].digits;
            let mut ca = pa.clone();
            let mut cb = pb.clone();
            for g in 0..genes {
                if rng.random_bool(0.5) {
                    let r = g * (ga.digits + 1)..(g + 1) * (ga.digits + 1);
                    ca[r.clone()].copy_from_slice(&pb[r.clone()]);
                    cb[r.clone()].copy_from_slice(&pa[r]);
                }
            }
            for c in [&mut ca, &mut cb] {
                let m = rng.random_range(0..=len.div_ceil(3));
                for _ in 0..m {
                    let k = rng.random_range(0..len);
                    c[k] = rng.random_range(0..10u8);
                }
            }
            children.push(ca);
            if children.len() < pop_n - keep {
                children.push(cb);
            }
            i += 2;
        }
        for c in children {
            pop.push(eval(c, prob));
        }
    }
    tournament(&mut pop, &mut rng);
    let out = pop
        .into_iter()
        .filter_map(|c| {
            let shot = c.shot?;
            Some(Candidate {
                p: decode(&c.digits, &bounds, ga.digits),
                shot,
            })
        })
        .collect();
    (out, gens)
}
