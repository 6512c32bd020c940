//! Matrix-free Jacobi-preconditioned conjugate gradients over a per-solve pair cache, for the
//! implicit systems of the step whose matrix is `A = D − C`: a positive diagonal `D` and
//! non-negative symmetric couplings `C` between neighbours (the implicit viscous term, the pore
//! pressure's Darcy drainage). The unknown may be a scalar or a vector whose components are
//! independent systems with the same matrix (each gets its own step lengths).
//!
//! Rows are cached in fixed blocks; every reduction sums the particles column by column of the
//! neighbour grid in its canonical order (`CellOrder`: by cell, then by id), and the columns in
//! order, so that the iterates depend neither on the thread count nor on the store's order.

use crate::split::Split;
use rayon::prelude::*;
use silt_math::{Real, Vec2};
use silt_particles::{CellOrder, MIN_COLUMNS_PER_TASK as MIN_COLUMNS, MIN_ENTRIES_PER_TASK as MIN_ENTRIES};

/// Rows per block of the pair cache and per fixed chunk of the reductions.
const ROWS: usize = 256;

/// Blocks of [`ROWS`] per rayon work item of the product: a small system's product takes
/// microseconds, less than waking another thread for it (see
/// [`silt_particles::MIN_ENTRIES_PER_TASK`]).
const MIN_BLOCKS: usize = 4;

/// An unknown of the solve: one value per row, with `N` (1 or 2) independent components.
pub(crate) trait Unknown: Copy + Default + Send + Sync {
    /// Number of independent components (at most 2).
    const N: usize;
    /// Component `c`.
    fn get(&self, c: usize) -> Real;
    /// `self · s`, component by component.
    fn scaled(self, s: Real) -> Self;
    /// `self / d`, component by component.
    fn divided(self, d: Real) -> Self;
    /// `self − other`.
    fn minus(self, other: Self) -> Self;
    /// `self + a ⊙ other` with one factor per component.
    fn plus_scaled(self, a: [Real; 2], other: Self) -> Self;
    /// The value of components `c` (the first `N` used).
    fn from_components(c: [Real; 2]) -> Self;
}

impl Unknown for Real {
    const N: usize = 1;
    #[inline]
    fn get(&self, _c: usize) -> Real {
        *self
    }
    #[inline]
    fn scaled(self, s: Real) -> Self {
        self * s
    }
    #[inline]
    fn divided(self, d: Real) -> Self {
        self / d
    }
    #[inline]
    fn minus(self, other: Self) -> Self {
        self - other
    }
    #[inline]
    fn plus_scaled(self, a: [Real; 2], other: Self) -> Self {
        self + a[0] * other
    }
    #[inline]
    fn from_components(c: [Real; 2]) -> Self {
        c[0]
    }
}

impl Unknown for Vec2 {
    const N: usize = 2;
    #[inline]
    fn get(&self, c: usize) -> Real {
        self[c]
    }
    #[inline]
    fn scaled(self, s: Real) -> Self {
        self * s
    }
    #[inline]
    fn divided(self, d: Real) -> Self {
        self / d
    }
    #[inline]
    fn minus(self, other: Self) -> Self {
        self - other
    }
    #[inline]
    fn plus_scaled(self, a: [Real; 2], other: Self) -> Self {
        Vec2::new(self.x + a[0] * other.x, self.y + a[1] * other.y)
    }
    #[inline]
    fn from_components(c: [Real; 2]) -> Self {
        Vec2::new(c[0], c[1])
    }
}

/// One block's couplings: row `k`'s pairs `(j, c_ij)` are `pairs[start[k]..start[k + 1]]`.
#[derive(Debug, Default)]
struct Block {
    start: Vec<u32>,
    pairs: Vec<(u32, Real)>,
}

/// The cached system and the solver's vectors, reused from step to step (no allocation once
/// the particle count is steady).
#[derive(Debug, Default)]
pub(crate) struct BlockedCg<T> {
    blocks: Vec<Block>,
    diag: Vec<Real>,
    rhs: Vec<T>,
    residual: Vec<T>,
    preconditioned: Vec<T>,
    direction: Vec<T>,
    product: Vec<T>,
    partial: Vec<[Real; 4]>,
}

impl<T: Unknown> BlockedCg<T> {
    /// Caches the system of `n` rows: `row(i, pairs)` pushes row i's couplings `(j, c_ij)` (the
    /// matrix entry is `−c_ij`) and returns its diagonal and right-hand side. Each block makes
    /// room for `pairs_per_row` couplings per row on average first (the neighbour list's
    /// disordered count, [`silt_particles::disordered_pairs_per_row`]), so that a system first
    /// assembled on a lattice does not grow, and allocate, once the flow has disordered it.
    pub(crate) fn assemble(
        &mut self,
        n: usize,
        pairs_per_row: Real,
        row: impl Fn(usize, &mut Vec<(u32, Real)>) -> (Real, T) + Sync,
    ) {
        let n_blocks = n.div_ceil(ROWS);
        self.blocks.resize_with(n_blocks.max(self.blocks.len()), Block::default);
        self.diag.resize(n, 0.0);
        self.rhs.resize(n, T::default());
        self.blocks[..n_blocks]
            .par_iter_mut()
            .zip(self.diag.par_chunks_mut(ROWS).zip(self.rhs.par_chunks_mut(ROWS)))
            .enumerate()
            .for_each(|(b, (block, (diag, rhs)))| {
                block.start.clear();
                block.pairs.clear();
                silt_particles::reserve_for_rows(&mut block.pairs, diag.len(), pairs_per_row);
                for k in 0..diag.len() {
                    block.start.push(block.pairs.len() as u32);
                    (diag[k], rhs[k]) = row(b * ROWS + k, &mut block.pairs);
                }
                block.start.push(block.pairs.len() as u32);
            });
    }

    /// `out = A x` with the assembled matrix.
    pub(crate) fn apply(&self, x: &[T], out: &mut [T]) {
        multiply(&self.blocks, &self.diag, x, out);
    }

    /// The assembled diagonal.
    pub(crate) fn diagonal(&self) -> &[Real] {
        &self.diag
    }

    /// Replaces every row's diagonal and right-hand side, `row(i) = (d_i, b_i)`, keeping the
    /// couplings: a system whose diagonal changes from one solve to the next (a Newton
    /// iteration) walks the neighbours once.
    pub(crate) fn reset_diagonal(&mut self, row: impl Fn(usize) -> (Real, T) + Sync) {
        self.diag
            .par_iter_mut()
            .zip(self.rhs.par_iter_mut())
            .enumerate()
            .with_min_len(MIN_ENTRIES)
            .for_each(|(i, (d, b))| (*d, *b) = row(i));
    }

    /// Solves the assembled system for `x` (in: the first guess) to a relative residual
    /// `‖r‖ ≤ tolerance ‖b‖` in every component, its sums taken in `order`; returns the
    /// iterations (reaching `max_iterations` is not an error: `x` is the last iterate).
    ///
    /// On a split run (`split`), the sums are over this process's columns, added over every
    /// process in column order, and the halo copies' entries of every vector a product reads
    /// (the first guess, each direction) are first overwritten by their owners': each process
    /// then takes the same iterates, to the bit, as one process would on its slab (the halo's
    /// own rows, which lack neighbours, are never read before the owners' values replace them).
    pub(crate) fn solve(
        &mut self,
        order: CellOrder<'_>,
        x: &mut [T],
        tolerance: Real,
        max_iterations: usize,
        mut split: Option<&mut Split>,
    ) -> usize {
        let n = x.len();
        debug_assert_eq!(order.len(), n, "the sums' order covers every row");
        let columns = split.as_ref().map_or(0..order.n_columns(), |s| s.own_columns());
        let blocks = &self.blocks;
        let apply = |x: &[T], out: &mut [T], diag: &[Real]| multiply(blocks, diag, x, out);
        let partial = &mut self.partial;
        let mut dots = |a: &[T], b: &[T], c: &[T], d: &[T], split: &mut Option<&mut Split>| {
            column_dots(order, columns.clone(), partial, split.as_deref_mut(), [a, b, c, d])
        };
        let (diag, rhs) = (&self.diag, &self.rhs);
        let (r, z, p, q) = (&mut self.residual, &mut self.preconditioned, &mut self.direction, &mut self.product);
        for v in [&mut *r, &mut *z, &mut *p, &mut *q] {
            v.resize(n, T::default());
        }
        if let Some(split) = split.as_deref_mut() {
            split.refresh_values(x);
        }
        apply(x, q, diag);
        r.par_iter_mut()
            .zip(rhs.par_iter().zip(q.par_iter()))
            .with_min_len(MIN_ENTRIES)
            .for_each(|(r, (b, q))| *r = b.minus(*q));
        z.par_iter_mut()
            .zip(r.par_iter().zip(diag.par_iter()))
            .with_min_len(MIN_ENTRIES)
            .for_each(|(z, (r, d))| *z = r.divided(*d));
        p.copy_from_slice(z);
        let (norms, mut rz) = dots(rhs, rhs, r, z, &mut split);
        let target = norms.map(|b| tolerance * tolerance * b.max(Real::MIN_POSITIVE));
        let converged = |rr: [Real; 2]| (0..T::N).all(|m| rr[m] <= target[m]);
        if converged(dots(r, r, r, r, &mut split).0) {
            return 0;
        }
        let mut iterations = 0;
        while iterations < max_iterations {
            iterations += 1;
            if let Some(split) = split.as_deref_mut() {
                split.refresh_values(p);
            }
            apply(p, q, diag);
            let (pq, _) = dots(p, q, p, q, &mut split);
            let alpha = [0, 1].map(|m| if pq[m] > 0.0 { rz[m] / pq[m] } else { 0.0 });
            x.par_iter_mut()
                .zip(p.par_iter())
                .with_min_len(MIN_ENTRIES)
                .for_each(|(x, p)| *x = x.plus_scaled(alpha, *p));
            r.par_iter_mut()
                .zip(q.par_iter())
                .with_min_len(MIN_ENTRIES)
                .for_each(|(r, q)| *r = r.plus_scaled(alpha.map(|a| -a), *q));
            z.par_iter_mut()
                .zip(r.par_iter().zip(diag.par_iter()))
                .with_min_len(MIN_ENTRIES)
                .for_each(|(z, (r, d))| *z = r.divided(*d));
            let (rr, rz_new) = dots(r, r, r, z, &mut split);
            if converged(rr) {
                break;
            }
            let beta = [0, 1].map(|m| if rz[m] > 0.0 { rz_new[m] / rz[m] } else { 0.0 });
            rz = rz_new;
            p.par_iter_mut()
                .zip(z.par_iter())
                .with_min_len(MIN_ENTRIES)
                .for_each(|(p, z)| *p = z.plus_scaled(beta, *p));
        }
        iterations
    }
}

/// Column-by-column sums of `v[0]·v[1]` and `v[2]·v[3]` per component, each column's particles in
/// the canonical order and the columns in order: over `columns` (all of `order`'s on one
/// process), added over every process in column order on a split run.
fn column_dots<T: Unknown>(
    order: CellOrder<'_>,
    columns: std::ops::Range<usize>,
    partial: &mut Vec<[Real; 4]>,
    split: Option<&mut Split>,
    [a, b, c, d]: [&[T]; 4],
) -> ([Real; 2], [Real; 2]) {
    partial.resize(columns.len(), [0.0; 4]);
    partial.par_iter_mut().zip(columns).with_min_len(MIN_COLUMNS).for_each(|(out, k)| {
        let mut acc = [0.0; 4];
        for &i in order.column(k) {
            let i = i as usize;
            for m in 0..T::N {
                acc[m] += a[i].get(m) * b[i].get(m);
                acc[2 + m] += c[i].get(m) * d[i].get(m);
            }
        }
        *out = acc;
    });
    let t = match split {
        Some(split) => {
            let mut t = [0.0; 4];
            split.column_sums(partial.as_flattened(), 4, &mut t);
            t
        }
        None => partial.iter().fold([0.0; 4], |t, p| [t[0] + p[0], t[1] + p[1], t[2] + p[2], t[3] + p[3]]),
    };
    ([t[0], t[1]], [t[2], t[3]])
}

/// `out = (D − C) x` over the cached blocks.
fn multiply<T: Unknown>(blocks: &[Block], diag: &[Real], x: &[T], out: &mut [T]) {
    out.par_chunks_mut(ROWS).enumerate().with_min_len(MIN_BLOCKS).for_each(|(b, out)| {
        let block = &blocks[b];
        for (k, o) in out.iter_mut().enumerate() {
            let i = b * ROWS + k;
            let mut y = x[i].scaled(diag[i]);
            for &(j, c) in &block.pairs[block.start[k] as usize..block.start[k + 1] as usize] {
                y = y.minus(x[j as usize].scaled(c));
            }
            *o = y;
        }
    });
}

/// `Σ_i term(i)` over the particles of `order`, column by column in its order and then over
/// the columns in order (`partial` holds the columns' sums, reused): the same sum whatever the
/// thread count and the store's order.
pub(crate) fn ordered_sum(order: CellOrder<'_>, partial: &mut Vec<Real>, term: impl Fn(usize) -> Real + Sync) -> Real {
    partial.resize(order.n_columns(), 0.0);
    partial.par_iter_mut().enumerate().with_min_len(MIN_COLUMNS).for_each(|(k, out)| {
        *out = order.column(k).iter().map(|&i| term(i as usize)).sum();
    });
    partial.iter().sum()
}
