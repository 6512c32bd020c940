//! Cell-linked-list neighbour search with a counting sort, filling a compressed neighbour list.

use crate::store::ParticleId;
use rayon::prelude::*;
use silt_math::{Real, Vec2};

/// Particles handled by one parallel work item. Fixed, so that the result does not depend on the
/// number of threads.
const BLOCK: usize = 256;

/// Neighbours of every particle in compressed-row form: row `i` lists the `j ≠ i` with
/// `|x_j − x_i| < search_radius` (strictly less: a pair at exactly the radius is not listed).
///
/// Rows are stored in fixed blocks of particles, each filled by one parallel work item, so the
/// list is built without a second copy; the order within a row is fixed by the cell layout (cells
/// column by column, bottom to top in a column) and, within a cell, by the particles' order in
/// the store or, with [`NeighbourSearch::build_by_id`], by their ids: then a row lists the same
/// neighbours in the same order whatever the store's order and whichever particles it holds
/// (what a domain split over processes needs), and at any thread count.
#[derive(Clone, Debug, Default)]
pub struct NeighbourList {
    /// Per block, `BLOCK + 1` row starts into that block's neighbours.
    offsets: Vec<u32>,
    blocks: Vec<Vec<u32>>,
    n_particles: usize,
    search_radius: Real,
    /// Period in x [m], or 0 when x is not periodic.
    period_x: Real,
}

impl NeighbourList {
    /// An empty list.
    pub fn new() -> Self {
        Self::default()
    }

    /// Neighbours of particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        let (b, k) = (i / BLOCK, i % BLOCK);
        let base = b * (BLOCK + 1) + k;
        &self.blocks[b][self.offsets[base] as usize..self.offsets[base + 1] as usize]
    }

    /// Number of particles (rows).
    #[inline]
    pub fn n_particles(&self) -> usize {
        self.n_particles
    }

    /// Total number of listed (directed) pairs.
    pub fn n_pairs(&self) -> usize {
        self.blocks.iter().take(self.n_particles.div_ceil(BLOCK)).map(Vec::len).sum()
    }

    /// Radius the list was built with [m].
    #[inline]
    pub fn search_radius(&self) -> Real {
        self.search_radius
    }

    /// Period in x [m] of the search the list was built with, if x is periodic.
    #[inline]
    pub fn period_x(&self) -> Option<Real> {
        (self.period_x > 0.0).then_some(self.period_x)
    }

    /// The separation `x_j − x_i` between two positions, taken to the nearest periodic image when
    /// x is periodic (the same convention the list was built with).
    #[inline(always)]
    pub fn separation(&self, xi: Vec2, xj: Vec2) -> Vec2 {
        let mut d = xj - xi;
        if self.period_x > 0.0 {
            d.x = nearest_image(d.x, self.period_x);
        }
        d
    }

    /// Makes room in every block of the list as built for `pairs_per_row` pairs per row on
    /// average (plus the slack of [`reserve_with_slack`]). A list first built on a lattice holds
    /// fewer pairs within its radius than the same particles hold once the flow has disordered
    /// them (12 against about 14.5 within 2.22 spacings): reserved for the disordered count at
    /// set-up, it need not grow, and allocate, once the run is under way.
    pub fn reserve_pairs_per_row(&mut self, pairs_per_row: Real) {
        let n = self.n_particles;
        for (b, block) in self.blocks.iter_mut().take(n.div_ceil(BLOCK)).enumerate() {
            reserve_for_rows(block, BLOCK.min(n - b * BLOCK), pairs_per_row);
        }
    }

    /// Heap bytes held (capacity).
    pub fn heap_bytes(&self) -> usize {
        let u = std::mem::size_of::<u32>();
        self.offsets.capacity() * u + self.blocks.iter().map(|b| b.capacity() * u).sum::<usize>()
    }
}

/// `dx` moved by a whole number of periods into `[−period/2, period/2]`.
#[inline(always)]
fn nearest_image(dx: Real, period: Real) -> Real {
    if dx > 0.5 * period {
        dx - period
    } else if dx < -0.5 * period {
        dx + period
    } else {
        dx
    }
}

/// Makes room for `additional` more elements, growing a full vector by an eighth of its length
/// (at least 64 slots) instead of the standard library's doubling: buffers that grow to their
/// size over the first steps and are then reused (neighbour rows, pair caches) hold about 6 %
/// slack on average instead of about 40 %, for a few more reallocations while they grow.
#[inline]
pub fn reserve_with_slack<T>(buffer: &mut Vec<T>, additional: usize) {
    if buffer.capacity() - buffer.len() < additional {
        buffer.reserve_exact(additional.max(buffer.len() / 8 + 64));
    }
}

/// Pairs within `radius` of a particle among others disordered uniformly at the rest spacing,
/// π (radius/spacing)² − 1: more than a lattice holds (12 against about 14.5 within 2.22
/// spacings), the count a pair buffer is reserved for so that it need not grow, and allocate,
/// once the flow has disordered the particles.
pub fn disordered_pairs_per_row(radius: Real, spacing: Real) -> Real {
    std::f64::consts::PI * (radius / spacing).powi(2) - 1.0
}

/// Makes room in `buffer` (of `rows` rows' pairs, from its current length) for `pairs_per_row`
/// pairs per row on average and an eighth more, with [`reserve_with_slack`].
pub fn reserve_for_rows<T>(buffer: &mut Vec<T>, rows: usize, pairs_per_row: Real) {
    let wanted = (rows as Real * pairs_per_row).ceil() as usize;
    let target = wanted + wanted / 8;
    if target > buffer.len() {
        reserve_with_slack(buffer, target - buffer.len());
    }
}

/// Placement of the cells: copied into parallel closures.
#[derive(Clone, Copy, Debug)]
struct Grid {
    origin: Vec2,
    /// Cell width in x: the search radius, or the period divided into whole cells no narrower.
    cell_size_x: Real,
    cell_size: Real,
    n_cells_x: usize,
    n_cells_y: usize,
    /// Period in x [m], or 0.
    period_x: Real,
}

impl Grid {
    #[inline]
    fn cell_coords(&self, x: Vec2) -> (usize, usize) {
        let dx = x.x - self.origin.x;
        let dx = if self.period_x > 0.0 { dx.rem_euclid(self.period_x) } else { dx };
        let cx = (dx / self.cell_size_x).floor();
        let cy = ((x.y - self.origin.y) / self.cell_size).floor();
        // NaN and far-away positions land in a border cell; `as` saturates.
        let cx = (cx.max(0.0) as usize).min(self.n_cells_x - 1);
        let cy = (cy.max(0.0) as usize).min(self.n_cells_y - 1);
        (cx, cy)
    }
}

/// The particles of a build grouped by the grid's columns (cells of one x range), each column's
/// in cell order bottom to top and, after [`NeighbourSearch::build_by_id`], by id within a cell.
///
/// A sum over particles taken column by column in this order, and then over the columns in
/// order, depends on the particles' positions and ids only: not on the store's order, the
/// thread count, or (for a domain split along x at column borders) the number of processes.
#[derive(Clone, Copy, Debug)]
pub struct CellOrder<'a> {
    order: &'a [u32],
    cell_start: &'a [u32],
    cells_per_column: usize,
}

impl<'a> CellOrder<'a> {
    /// Number of columns.
    pub fn n_columns(&self) -> usize {
        (self.cell_start.len() - 1) / self.cells_per_column
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// True when the build held no particles.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The store indices of column `c`'s particles, in order.
    pub fn column(&self, c: usize) -> &'a [u32] {
        let start = self.cell_start[c * self.cells_per_column] as usize;
        let end = self.cell_start[(c + 1) * self.cells_per_column] as usize;
        &self.order[start..end]
    }
}

/// A uniform grid of square cells of side `search_radius`, rebuilt from positions by a counting
/// sort; it fills a [`NeighbourList`].
///
/// The grid covers a fixed box; a particle outside it is counted in the nearest border cell, so a
/// stray particle costs time but never breaks the search (the solver's health check reports it).
/// All buffers are kept between builds: a build allocates nothing once the particle count is
/// steady.
#[derive(Clone, Debug)]
pub struct NeighbourSearch {
    grid: Grid,
    search_radius: Real,
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
}

impl NeighbourSearch {
    /// A search over the box `[min, max]` for pairs closer than `search_radius` [m].
    ///
    /// # Panics
    /// If `search_radius` is not positive and finite or the box is empty (callers validate input).
    pub fn new(min: Vec2, max: Vec2, search_radius: Real) -> Self {
        assert!(search_radius > 0.0 && search_radius.is_finite(), "search radius must be > 0");
        assert!(max.x > min.x && max.y > min.y, "search box must not be empty");
        let cell_size = search_radius;
        let n_cells_x = (((max.x - min.x) / cell_size).ceil() as usize).max(1);
        let n_cells_y = (((max.y - min.y) / cell_size).ceil() as usize).max(1);
        Self {
            grid: Grid { origin: min, cell_size_x: cell_size, cell_size, n_cells_x, n_cells_y, period_x: 0.0 },
            search_radius,
            cell_of: Vec::new(),
            cell_start: vec![0; n_cells_x * n_cells_y + 1],
            sorted: Vec::new(),
        }
    }

    /// A search periodic in x with period `x_max − x_min`: a particle near one end sees those
    /// near the other, and separations are taken to the nearest image
    /// ([`NeighbourList::separation`]). In y it covers `[y_min, y_max]` as [`new`](Self::new).
    ///
    /// # Panics
    /// If the period does not hold three whole cells of one search radius (a cell would then see
    /// its own images; callers validate input), or as [`new`](Self::new).
    pub fn periodic_x(min: Vec2, max: Vec2, search_radius: Real) -> Self {
        let period = max.x - min.x;
        // Whole cells no narrower than the radius, at least three of them (computed as the
        // division rounds: a period of exactly three radii may give 2.999…, which is refused).
        let n_cells_x = (period / search_radius).floor() as usize;
        assert!(n_cells_x >= 3, "a periodic length must be more than three search radii");
        let mut search = Self::new(min, max, search_radius);
        search.grid.n_cells_x = n_cells_x;
        search.grid.cell_size_x = period / n_cells_x as Real;
        search.grid.period_x = period;
        search.cell_start = vec![0; n_cells_x * search.grid.n_cells_y + 1];
        search
    }

    /// Period in x [m], if the search is periodic.
    pub fn period_x(&self) -> Option<Real> {
        (self.grid.period_x > 0.0).then_some(self.grid.period_x)
    }

    /// Radius of the search [m].
    pub fn search_radius(&self) -> Real {
        self.search_radius
    }

    /// Number of cells in x and y.
    pub fn n_cells(&self) -> (usize, usize) {
        (self.grid.n_cells_x, self.grid.n_cells_y)
    }

    /// Sorts particles into cells (counting sort, stable in particle order).
    fn bin(&mut self, positions: &[Vec2]) {
        let n = positions.len();
        self.cell_of.resize(n, 0);
        let grid = self.grid;
        self.cell_of.par_iter_mut().zip(positions.par_iter()).with_min_len(crate::MIN_ENTRIES_PER_TASK).for_each(
            |(c, &x)| {
                let (cx, cy) = grid.cell_coords(x);
                *c = (cx * grid.n_cells_y + cy) as u32;
            },
        );
        let n_cells = grid.n_cells_x * grid.n_cells_y;
        self.cell_start.clear();
        self.cell_start.resize(n_cells + 1, 0);
        for &c in &self.cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..n_cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.sorted.resize(n, 0);
        // Scatter with a running cursor per cell; `cell_start[c]` is restored afterwards.
        for (i, &c) in self.cell_of.iter().enumerate() {
            let slot = &mut self.cell_start[c as usize];
            self.sorted[*slot as usize] = i as u32;
            *slot += 1;
        }
        for c in (1..=n_cells).rev() {
            self.cell_start[c] = self.cell_start[c - 1];
        }
        self.cell_start[0] = 0;
    }

    /// The grid column that holds `x` (as the search bins it: a point outside the grid is in
    /// the nearest border column); columns are one search radius wide, from the box's `min.x`.
    pub fn column_of(&self, x: Vec2) -> usize {
        self.grid.cell_coords(x).0
    }

    /// The particles of the last build column by column (see [`CellOrder`]).
    pub fn cell_columns(&self) -> CellOrder<'_> {
        CellOrder { order: &self.sorted, cell_start: &self.cell_start, cells_per_column: self.grid.n_cells_y }
    }

    /// Particle indices sorted by cell: reordering the store by this permutation (see
    /// `Particles::permute`) puts spatial neighbours close in memory.
    /// Valid after [`build`](Self::build) until the positions change.
    pub fn cell_order(&self) -> &[u32] {
        &self.sorted
    }

    /// Rebuilds the cell lists from `positions` and writes every pair closer than the search
    /// radius into `list`; within a cell, particles are taken in store order.
    pub fn build(&mut self, positions: &[Vec2], list: &mut NeighbourList) {
        self.bin(positions);
        self.fill(positions, list);
    }

    /// As [`build`](Self::build), with the particles of each cell taken in the order of their
    /// ids (`ids[i]` is particle i's): every row of the list, and the cell order
    /// ([`cell_order`](Self::cell_order)), then depend on the particles' positions and ids only,
    /// not on where they sit in the store.
    pub fn build_by_id(&mut self, positions: &[Vec2], ids: &[ParticleId], list: &mut NeighbourList) {
        self.sort_by_cell_and_id(positions, ids);
        self.fill(positions, list);
    }

    /// Bins `positions` as [`build_by_id`](Self::build_by_id) does, without writing a list:
    /// what a reordering of the store needs (the order is then [`cell_order`](Self::cell_order)).
    pub fn sort_by_cell_and_id(&mut self, positions: &[Vec2], ids: &[ParticleId]) {
        assert_eq!(ids.len(), positions.len(), "one id per particle");
        self.bin(positions);
        // Cells hold a handful of particles, nearly in id order after a reorder: sorting each
        // slice costs little beside the pair search.
        for c in 0..self.cell_start.len() - 1 {
            let range = self.cell_start[c] as usize..self.cell_start[c + 1] as usize;
            if range.len() > 1 {
                self.sorted[range].sort_unstable_by_key(|&j| ids[j as usize]);
            }
        }
    }

    /// Writes every pair closer than the search radius into `list` from the binned cells.
    fn fill(&self, positions: &[Vec2], list: &mut NeighbourList) {
        let grid = self.grid;
        let n = positions.len();
        let n_blocks = n.div_ceil(BLOCK);
        if list.blocks.len() < n_blocks {
            list.blocks.resize_with(n_blocks, Vec::new);
        }
        list.offsets.resize(n_blocks * (BLOCK + 1), 0);
        list.n_particles = n;
        list.search_radius = self.search_radius;
        list.period_x = grid.period_x;
        let r2 = self.search_radius * self.search_radius;
        let cell_start = &self.cell_start;
        let sorted = &self.sorted;
        list.blocks[..n_blocks].par_iter_mut().zip(list.offsets.par_chunks_mut(BLOCK + 1)).enumerate().for_each(
            |(b, (nbrs, offsets))| {
                nbrs.clear();
                offsets[0] = 0;
                let start = b * BLOCK;
                let end = (start + BLOCK).min(n);
                for (k, i) in (start..end).enumerate() {
                    let xi = positions[i];
                    let (cx, cy) = grid.cell_coords(xi);
                    let y_lo = cy.saturating_sub(1);
                    let y_hi = (cy + 1).min(grid.n_cells_y - 1);
                    let ny = grid.n_cells_y;
                    // The candidates of each column: cells y_lo..=y_hi of one column are
                    // contiguous in the sorted order.
                    let range = |column_x: usize| {
                        let first = column_x * ny;
                        &sorted[cell_start[first + y_lo] as usize..cell_start[first + y_hi + 1] as usize]
                    };
                    let columns = if grid.period_x > 0.0 {
                        // Three distinct columns (the period spans at least three), wrapped.
                        let nx = grid.n_cells_x;
                        [Some((cx + nx - 1) % nx), Some(cx), Some((cx + 1) % nx)]
                    } else {
                        [cx.checked_sub(1), Some(cx), (cx + 1 < grid.n_cells_x).then_some(cx + 1)]
                    };
                    let candidates: usize = columns.iter().flatten().map(|&c| range(c).len()).sum();
                    let period = grid.period_x;
                    // By value: the candidate loop then keeps xi and the period in registers
                    // (the stores to its stack buffer had them reloaded through references).
                    let separation = move |j: u32| {
                        let mut d = positions[j as usize] - xi;
                        if period > 0.0 {
                            d.x = nearest_image(d.x, period);
                        }
                        d
                    };
                    if candidates <= CANDIDATES_ON_STACK {
                        // Every candidate is written and the count moves only for a neighbour:
                        // no branch on the test, which a disordered flow makes unpredictable, and
                        // one copy into the row.
                        let mut found = [0u32; CANDIDATES_ON_STACK];
                        let mut count = 0;
                        // Copies in registers, as `separation`'s.
                        let (r2, own) = (r2, i as u32);
                        for &c in columns.iter().flatten() {
                            for &j in range(c) {
                                let d = separation(j);
                                found[count] = j;
                                count += usize::from((d.x * d.x + d.y * d.y < r2) & (j != own));
                            }
                        }
                        reserve_with_slack(nbrs, count);
                        nbrs.extend_from_slice(&found[..count]);
                    } else {
                        for &c in columns.iter().flatten() {
                            for &j in range(c) {
                                let d = separation(j);
                                if j as usize != i && d.x * d.x + d.y * d.y < r2 {
                                    reserve_with_slack(nbrs, 1);
                                    nbrs.push(j);
                                }
                            }
                        }
                    }
                    offsets[k + 1] = nbrs.len() as u32;
                }
            },
        );
    }

    /// Heap bytes held (capacity), for memory estimates.
    pub fn heap_bytes(&self) -> usize {
        let u = std::mem::size_of::<u32>();
        (self.cell_of.capacity() + self.cell_start.capacity() + self.sorted.capacity()) * u
    }
}

/// Candidates of one particle (the particles of its 3 × 3 cells) that the list's fill gathers on
/// the stack; a particle with more (a very compressed or stacked region) takes the slower path.
/// A disordered flow at rest spacing puts about 44 there (cells of 2.22 l0).
const CANDIDATES_ON_STACK: usize = 128;

/// The O(N²) reference search: for each `i`, every `j ≠ i` with `|x_j − x_i| < radius`, ascending.
/// For tests only.
pub fn brute_force_neighbours(positions: &[Vec2], radius: Real) -> Vec<Vec<u32>> {
    // An infinite period is no period: the nearest image is the particle itself.
    brute_force_neighbours_periodic_x(positions, radius, Real::INFINITY)
}

/// [`brute_force_neighbours`] with x periodic of period `period` (nearest image). For tests only.
pub fn brute_force_neighbours_periodic_x(positions: &[Vec2], radius: Real, period: Real) -> Vec<Vec<u32>> {
    let r2 = radius * radius;
    positions
        .iter()
        .enumerate()
        .map(|(i, &xi)| {
            positions
                .iter()
                .enumerate()
                .filter(|&(j, &xj)| {
                    let d = Vec2::new(nearest_image(xj.x - xi.x, period), xj.y - xi.y);
                    j != i && d.norm_squared() < r2
                })
                .map(|(j, _)| j as u32)
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_math::vec2;

    #[test]
    fn a_buffer_grown_with_slack_holds_at_most_an_eighth_spare() {
        // Doubling would leave up to the whole length spare (8,192 slots for 4,097 elements).
        let mut buffer: Vec<u32> = Vec::new();
        let mut reallocations = 0;
        for k in 0..100_000u32 {
            let capacity = buffer.capacity();
            reserve_with_slack(&mut buffer, 1);
            reallocations += usize::from(buffer.capacity() != capacity);
            buffer.push(k);
            assert!(
                buffer.capacity() <= buffer.len() + buffer.len() / 8 + 64,
                "len {}, capacity {}",
                buffer.len(),
                buffer.capacity()
            );
        }
        // Still geometric growth: about log(100,000 / 64) / log(9/8) reallocations, not one per push.
        assert!(reallocations < 80, "{reallocations} reallocations");
        // Room for a whole slice at once.
        reserve_with_slack(&mut buffer, 50_000);
        assert!(buffer.capacity() >= buffer.len() + 50_000);
    }

    fn sorted_rows(list: &NeighbourList) -> Vec<Vec<u32>> {
        (0..list.n_particles())
            .map(|i| {
                let mut row = list.of(i).to_vec();
                row.sort_unstable();
                row
            })
            .collect()
    }

    /// A small deterministic pseudo-random sequence (no RNG dependency needed for tests).
    fn lcg(state: &mut u64) -> Real {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 11) as Real / (1u64 << 53) as Real
    }

    #[test]
    fn matches_brute_force_on_random_cloud() {
        let mut s = 7u64;
        let pts: Vec<Vec2> = (0..2000).map(|_| vec2(lcg(&mut s) * 3.0, lcg(&mut s) * 2.0)).collect();
        let radius = 0.11;
        let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(3.0, 2.0), radius);
        let mut list = NeighbourList::new();
        search.build(&pts, &mut list);
        assert_eq!(sorted_rows(&list), brute_force_neighbours(&pts, radius));
        assert!(list.n_pairs() > 2000, "the cloud must actually have pairs");
    }

    #[test]
    fn a_crowded_region_has_the_same_pairs_as_the_rest() {
        // 400 particles inside one 0.07 m square (more candidates than the stack holds, the
        // slower path) beside a sparse cloud (the stack's path); 4 of them exactly stacked.
        let mut s = 17u64;
        let mut pts: Vec<Vec2> = (0..400).map(|_| vec2(1.0 + 0.07 * lcg(&mut s), 1.0 + 0.07 * lcg(&mut s))).collect();
        pts.extend((0..4).map(|_| vec2(0.5, 0.5)));
        pts.extend((0..1500).map(|_| vec2(lcg(&mut s) * 3.0, lcg(&mut s) * 2.0)));
        let radius = 0.11;
        const { assert!(400 > CANDIDATES_ON_STACK, "the crowd must overflow the stack") };
        let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(3.0, 2.0), radius);
        let mut list = NeighbourList::new();
        search.build(&pts, &mut list);
        assert_eq!(sorted_rows(&list), brute_force_neighbours(&pts, radius));
        assert!(list.of(0).len() >= 399, "a crowd particle sees the whole crowd");
    }

    #[test]
    fn periodic_search_matches_brute_force_with_images() {
        let mut s = 5u64;
        // Period 0.5 = 4.5 radii: cells are 0.125 wide (4 of them), wider than the radius.
        let pts: Vec<Vec2> = (0..800).map(|_| vec2(lcg(&mut s) * 0.5 - 0.2, lcg(&mut s))).collect();
        let radius = 0.11;
        let mut search = NeighbourSearch::periodic_x(vec2(-0.2, 0.0), vec2(0.3, 1.0), radius);
        let mut list = NeighbourList::new();
        search.build(&pts, &mut list);
        assert_eq!(list.period_x(), Some(0.5));
        assert_eq!(sorted_rows(&list), brute_force_neighbours_periodic_x(&pts, radius, 0.5));
        // Pairs across the seam are there, and their separation is short.
        let (a, b) = (vec2(-0.19, 0.5), vec2(0.29, 0.5));
        assert!((list.separation(a, b).x + 0.02).abs() < 1e-12);
        // A particle outside the period (not yet wrapped) is binned at its image.
        let moved = [vec2(0.31, 0.2), vec2(-0.18, 0.2)];
        search.build(&moved, &mut list);
        assert_eq!(list.of(0), &[1]);
    }

    #[test]
    fn pair_at_exactly_the_radius_is_excluded() {
        // Spacing 0.25 is exact in binary, so the lattice distances are exact.
        let l0 = 0.25;
        let pts: Vec<Vec2> = (0..8).flat_map(|i| (0..8).map(move |j| vec2(i as Real * l0, j as Real * l0))).collect();
        let radius = 2.0 * l0;
        let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(2.0, 2.0), radius);
        let mut list = NeighbourList::new();
        search.build(&pts, &mut list);
        let rows = sorted_rows(&list);
        assert_eq!(rows, brute_force_neighbours(&pts, radius));
        // An interior particle sees exactly the 8 lattice points closer than 2 l0 (not the four at 2 l0).
        let interior = 3 * 8 + 3;
        assert_eq!(rows[interior].len(), 8);
        // Slightly larger: the four at 2 l0 come in.
        let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(2.0, 2.0), radius * 1.0001);
        search.build(&pts, &mut list);
        assert_eq!(list.of(interior).len(), 12);
    }

    #[test]
    fn particles_outside_the_box_are_still_found() {
        let pts = vec![vec2(-5.0, -5.0), vec2(-5.05, -5.0), vec2(0.5, 0.5), vec2(9.0, 9.0)];
        let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(1.0, 1.0), 0.1);
        let mut list = NeighbourList::new();
        search.build(&pts, &mut list);
        assert_eq!(sorted_rows(&list), brute_force_neighbours(&pts, 0.1));
    }

    #[test]
    fn same_list_at_any_thread_count() {
        let mut s = 11u64;
        let pts: Vec<Vec2> = (0..5000).map(|_| vec2(lcg(&mut s), lcg(&mut s))).collect();
        let build = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(1.0, 1.0), 0.03);
                let mut list = NeighbourList::new();
                search.build(&pts, &mut list);
                (0..list.n_particles()).map(|i| list.of(i).to_vec()).collect::<Vec<_>>()
            })
        };
        assert_eq!(build(1), build(4));
    }

    #[test]
    fn cell_order_is_a_permutation_grouping_cells() {
        let mut s = 3u64;
        let pts: Vec<Vec2> = (0..500).map(|_| vec2(lcg(&mut s), lcg(&mut s))).collect();
        let mut search = NeighbourSearch::new(vec2(0.0, 0.0), vec2(1.0, 1.0), 0.1);
        let mut list = NeighbourList::new();
        search.build(&pts, &mut list);
        let mut order = search.cell_order().to_vec();
        let cells: Vec<u32> = order.iter().map(|&i| search.cell_of[i as usize]).collect();
        assert!(cells.windows(2).all(|w| w[0] <= w[1]));
        order.sort_unstable();
        assert_eq!(order, (0..500).collect::<Vec<u32>>());
    }

    /// Rows by id do not depend on where the particles sit in the store, in the plain and the
    /// periodic grid; the columns of `cell_columns` hold each particle once, in order of x.
    #[test]
    fn rows_by_id_are_the_same_whatever_the_store_order() {
        let mut s = 13u64;
        let n = 1500;
        let pts: Vec<Vec2> = (0..n).map(|_| vec2(lcg(&mut s) * 2.0, lcg(&mut s) * 1.0)).collect();
        let ids: Vec<ParticleId> = (0..n as u64).map(|k| ParticleId(1000 + 7 * k)).collect();
        // A fixed shuffle.
        let mut order: Vec<usize> = (0..n).collect();
        for k in (1..n).rev() {
            order.swap(k, (lcg(&mut s) * (k + 1) as Real) as usize);
        }
        let (shuffled_pts, shuffled_ids): (Vec<Vec2>, Vec<ParticleId>) =
            order.iter().map(|&k| (pts[k], ids[k])).unzip();
        let rows = |search: &mut NeighbourSearch, pts: &[Vec2], ids: &[ParticleId]| {
            let mut list = NeighbourList::new();
            search.build_by_id(pts, ids, &mut list);
            let mut rows: Vec<(ParticleId, Vec<ParticleId>)> =
                (0..pts.len()).map(|i| (ids[i], list.of(i).iter().map(|&j| ids[j as usize]).collect())).collect();
            rows.sort_unstable_by_key(|r| r.0);
            let columns = search.cell_columns();
            let seen: usize = (0..columns.n_columns()).map(|c| columns.column(c).len()).sum();
            assert_eq!(seen, pts.len());
            for c in 1..columns.n_columns() {
                let (left, right) = (columns.column(c - 1), columns.column(c));
                if let (Some(&a), Some(&b)) = (left.last(), right.first()) {
                    assert!(pts[a as usize].x <= pts[b as usize].x);
                }
            }
            rows
        };
        for periodic in [false, true] {
            let make = || {
                if periodic {
                    NeighbourSearch::periodic_x(vec2(0.0, 0.0), vec2(2.0, 1.0), 0.07)
                } else {
                    NeighbourSearch::new(vec2(0.0, 0.0), vec2(2.0, 1.0), 0.07)
                }
            };
            let kept = rows(&mut make(), &pts, &ids);
            let shuffled = rows(&mut make(), &shuffled_pts, &shuffled_ids);
            assert!(kept.iter().map(|r| r.1.len()).sum::<usize>() > n, "the cloud must have pairs");
            assert!(kept == shuffled, "periodic {periodic}");
        }
    }
}
