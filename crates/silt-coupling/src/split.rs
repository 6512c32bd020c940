//! A simulation that holds one slab of a domain split along x over several processes (issue 17),
//! and gives the same bits as the whole domain on one process.
//!
//! **Deep halo.** Each process holds its slab's particles and, as copies, every particle within
//! `halo_columns` columns of the neighbour grid on each side (a column is one search radius
//! r_e + skin wide). It runs the whole step on all of them, the copies included, exactly as one
//! process would. A stage that reads its neighbours spoils a copy only where the copy's own
//! neighbours are missing: the error enters at the halo's outer edge and moves in by one column
//! per such stage. With more halo columns than the step has neighbour-reading stages (see
//! [`Split::halo_columns`]), every particle of the slab, and those a column or two beyond it, end the
//! step exactly as on one process. At the start of the next step the copies are overwritten by
//! their owners' values (the *refresh*): one exchange per step instead of one per stage, at the
//! price of computing the halo twice.
//!
//! **Repartition.** When the neighbour list is rebuilt at a step's start (at the same steps as on
//! one process, since the decision is a maximum over all processes), the particles are dealt out
//! again: each process sends every particle of its slab, by the column of its current position,
//! to every process whose slab or halo holds that column; slabs are first moved if their particle
//! counts drift apart (integer arithmetic on the gathered counts: every process moves them
//! alike). After a rebuild within a step (at x*), the next step starts with a repartition that
//! keeps that list: the particles travel with their build positions, by whose columns the halos
//! are chosen, and each process rebuilds the same rows from them. So between repartitions no
//! particle moves more than half the skin, less than a column, from where the halos were cut,
//! and each process's store, and its lists of which copies come from where, stay fixed.
//!
//! **Owned.** A particle belongs to the slab holding the column of its position (for a
//! repartition and a step's decisions) or of its position at the last build (for the sums, taken
//! column by column in the list's canonical order). Either way each particle counts on exactly
//! one process, with its exact value.
//!
//! **Implicit solves.** The implicit viscous solve's conjugate gradient refreshes the halo of
//! every vector its product reads (the first guess, each direction) and sums its dot products
//! over the processes' columns in column order (`krylov::BlockedCg::solve`). The PPE's
//! consistent solve does the same through [`silt_pressure::Spread`], which `Split` implements:
//! its sweeps (or conjugate-gradient and MPRGP products) refresh the halo of the vector they
//! read, its density error and dot products are column sums, and the pressure's halo is
//! refreshed after the solve. A PPE run then gives the same bits on any number of processes.
//!
//! What a split run cannot do yet is refused at setup ([`unsupported`]): the PPE's λ-Laplacian
//! system (assembled and factorised whole), the pore-pressure solve (its Newton line searches
//! would need the same treatment), open boundaries (particles created or counted at sections),
//! and a periodic x.

use crate::krylov::Unknown;
use silt_math::{Real, Vec2};
use silt_parallel::Processes;
use silt_particles::{CellOrder, NeighbourSearch, Particles, RecordError, Slabs};
use silt_pressure::Spread;
use std::ops::Range;
use std::time::Instant;

/// Columns of halo beyond the step's chain of neighbour-reading stages: one because a
/// particle's build column, by which the halos are cut, may be a column from its current one
/// (it moves up to half the skin between builds), one because a refresh takes a copy from the
/// process whose slab holds its build column, which may be a column from where it is now.
pub const HALO_MARGIN: usize = 2;

/// Wall-clock seconds a process of a split run spent in its exchanges so far, by kind (the
/// communication a split run adds to the step; the halo's redundant work is not in it).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct SplitTiming {
    /// Refreshing the halo copies at a step's start.
    pub halo_refresh_seconds: f64,
    /// Repartitions: dealing the particles out again, the counts and the slabs' moves.
    pub repartition_seconds: f64,
    /// The implicit solves' halo refreshes before their products.
    pub solve_refresh_seconds: f64,
    /// Reductions: maxima and column sums.
    pub reduction_seconds: f64,
    /// Gathering the whole domain on the first process for output.
    pub output_gather_seconds: f64,
    /// Halo refreshes and repartitions (each a step's start).
    pub n_refreshes: u64,
    /// Repartitions.
    pub n_repartitions: u64,
}

/// Slabs are moved at a repartition when the largest holds this much more than the mean.
pub const IMBALANCE_LIMIT: f64 = 1.1;

/// The slab this process holds and what it exchanges with the others.
pub struct Split {
    processes: Box<dyn Processes + Send>,
    slabs: Slabs,
    halo_columns: usize,
    /// Per rank, the local indices (in id order) whose records it gets at a refresh.
    send: Vec<Vec<u32>>,
    /// Per rank, the local indices (in id order) its records overwrite at a refresh.
    receive: Vec<Vec<u32>>,
    outgoing: Vec<Vec<u8>>,
    incoming: Vec<Vec<u8>>,
    gathered: Vec<f64>,
    counts: Vec<f64>,
    /// The list was rebuilt since the last repartition: the next step starts with one.
    pub(crate) stale: bool,
    timing: SplitTiming,
    /// The reductions' share of `timing`, kept apart: they take `&self`.
    reduction_seconds: std::cell::Cell<f64>,
}

/// Why a scene cannot run split over several processes, if it cannot (`pressure`: why its
/// pressure method cannot, if it cannot).
pub(crate) fn unsupported(
    pressure: Option<&'static str>,
    pore_pressure: bool,
    open_boundaries: bool,
    periodic_x: bool,
) -> Option<String> {
    if let Some(what) = pressure {
        Some(format!("{what}: run on one process"))
    } else if pore_pressure {
        Some("the pore-pressure module (a global solve): run on one process".into())
    } else if open_boundaries {
        Some("open boundaries (inlets, outlets, sinks): run on one process".into())
    } else if periodic_x {
        Some("a periodic x: run on one process".into())
    } else {
        None
    }
}

impl Split {
    /// The split of a store that holds every particle (a scene just built, or a checkpoint read
    /// on every process), its list built at `built_at`: slabs balanced by the particles per
    /// column, and which particles this process keeps (its slab's and its halo's, by the
    /// column they were binned in at that build, the columns its lists are then made of).
    pub(crate) fn new(
        processes: Box<dyn Processes + Send>,
        search: &NeighbourSearch,
        built_at: &[Vec2],
        neighbour_stages: usize,
    ) -> Result<(Self, Vec<bool>), silt_particles::DecompositionError> {
        let n_columns = search.n_cells().0;
        let mut counts = vec![0u64; n_columns];
        for x in built_at {
            counts[search.column_of(*x)] += 1;
        }
        let size = processes.size();
        let slabs = Slabs::balanced(&counts, size, 1)?;
        let split = Split {
            processes,
            slabs,
            halo_columns: neighbour_stages + HALO_MARGIN,
            send: vec![Vec::new(); size],
            receive: vec![Vec::new(); size],
            outgoing: vec![Vec::new(); size],
            incoming: vec![Vec::new(); size],
            gathered: Vec::new(),
            counts: Vec::new(),
            stale: false,
            timing: SplitTiming::default(),
            reduction_seconds: std::cell::Cell::new(0.0),
        };
        let reach = split.reach(split.rank());
        let keep = built_at.iter().map(|x| reach.contains(&search.column_of(*x))).collect();
        Ok((split, keep))
    }

    /// This process's rank.
    pub fn rank(&self) -> usize {
        self.processes.rank()
    }

    /// The number of processes.
    pub fn size(&self) -> usize {
        self.processes.size()
    }

    /// Columns of halo on each side of a slab: one per neighbour-reading stage of the step (an
    /// inexact copy at the halo's outer edge spoils its neighbours, at most one column further
    /// in, at each), and [`HALO_MARGIN`].
    pub fn halo_columns(&self) -> usize {
        self.halo_columns
    }

    /// Seconds spent in exchanges so far.
    pub fn timing(&self) -> SplitTiming {
        SplitTiming { reduction_seconds: self.reduction_seconds.get(), ..self.timing }
    }

    /// The slabs.
    pub fn slabs(&self) -> &Slabs {
        &self.slabs
    }

    /// The columns rank `r` holds, its slab and its halo.
    fn reach(&self, r: usize) -> Range<usize> {
        let own = self.slabs.columns(r);
        own.start.saturating_sub(self.halo_columns)..(own.end + self.halo_columns).min(self.slabs.n_columns())
    }

    /// True if column `c` is in this process's slab.
    pub fn owns_column(&self, c: usize) -> bool {
        self.slabs.columns(self.rank()).contains(&c)
    }

    /// This process's columns (its slab's), in order.
    pub fn own_columns(&self) -> Range<usize> {
        self.slabs.columns(self.rank())
    }

    /// The largest `local` over the processes.
    pub fn max(&self, local: Real) -> Real {
        let started = Instant::now();
        let largest = self.processes.max(local);
        self.reduction_seconds.set(self.reduction_seconds.get() + started.elapsed().as_secs_f64());
        largest
    }

    /// True if `local` is true on any process.
    pub fn any(&self, local: bool) -> bool {
        self.max(if local { 1.0 } else { 0.0 }) > 0.0
    }

    /// The sums over the whole domain of `width` quantities whose per-column partials this
    /// process gives for its own columns (`partials[k * width + q]`, column by column): every
    /// process's partials gathered in rank order, which is column order, and added column after
    /// column: one process's bits. A process may also give one partial for its whole slab (a
    /// count): the sum is then over the processes in rank order. The buffer is reused.
    pub fn column_sums(&mut self, partials: &[f64], width: usize, sums: &mut [f64]) {
        let started = Instant::now();
        self.processes.gather_all(partials, &mut self.gathered);
        self.reduction_seconds.set(self.reduction_seconds.get() + started.elapsed().as_secs_f64());
        sums.fill(0.0);
        for column in self.gathered.chunks_exact(width) {
            for (s, v) in sums.iter_mut().zip(column) {
                *s += v;
            }
        }
    }

    /// Deals the particles out again (see the module's notes). Every particle of this slab,
    /// by the column of its current position (where this process's copy is exact), goes to
    /// each process that holds its column: the column of its current position when the list is
    /// about to be rebuilt there (`built_at` `None`), or else of its position at the last build
    /// (`built_at`), whose list the processes then rebuild from those positions, the same rows
    /// as before. Slabs are moved first if they hold too uneven counts. Returns the new local
    /// store, unsorted, and with `built_at` its particles' build positions.
    pub(crate) fn repartition(
        &mut self,
        particles: &Particles,
        built_at: Option<&[Vec2]>,
        search: &NeighbourSearch,
    ) -> Result<(Particles, Vec<Vec2>), RecordError> {
        let started = Instant::now();
        self.timing.n_repartitions += 1;
        self.timing.n_refreshes += 1;
        let own = self.own_columns();
        let n_columns = self.slabs.n_columns();
        let size = self.size();
        let column = |x: Vec2| search.column_of(x);
        // The slabs' counts, gathered (exact in f64: whole numbers far below 2^53).
        self.counts.clear();
        self.counts.resize(n_columns, 0.0);
        for x in &particles.position {
            let c = column(*x);
            if own.contains(&c) {
                self.counts[c] += 1.0;
            }
        }
        self.processes.gather_all(&self.counts, &mut self.gathered);
        let mut totals = vec![0u64; n_columns];
        for rank_counts in self.gathered.chunks_exact(n_columns) {
            for (t, &c) in totals.iter_mut().zip(rank_counts) {
                *t += c as u64;
            }
        }
        if self.slabs.imbalance(&totals) > IMBALANCE_LIMIT
            && let Ok(balanced) = Slabs::balanced(&totals, size, 1)
        {
            self.slabs = balanced;
        }
        let reaches: Vec<Range<usize>> = (0..size).map(|r| self.reach(r)).collect();
        for out in &mut self.outgoing {
            out.clear();
        }
        for i in 0..particles.len() {
            if !own.contains(&column(particles.position[i])) {
                continue;
            }
            let at = built_at.map(|b| b[i]);
            let listed = column(at.unwrap_or(particles.position[i]));
            for (r, reach) in reaches.iter().enumerate() {
                if reach.contains(&listed) {
                    let out = &mut self.outgoing[r];
                    particles.encode(i, out);
                    if let Some(at) = at {
                        out.extend_from_slice(&at.x.to_le_bytes());
                        out.extend_from_slice(&at.y.to_le_bytes());
                    }
                }
            }
        }
        self.processes.exchange(&self.outgoing, &mut self.incoming);
        let mut local = particles.empty_like();
        let mut local_built_at = Vec::new();
        let len = particles.record_len() + if built_at.is_some() { 16 } else { 0 };
        for records in &self.incoming {
            for record in records.chunks(len) {
                read_record(&mut local, &mut local_built_at, record, built_at.is_some())?;
            }
        }
        if built_at.is_none() {
            local_built_at.clone_from(&local.position);
        }
        self.timing.repartition_seconds += started.elapsed().as_secs_f64();
        Ok((local, local_built_at))
    }

    /// After a repartition and the local build: which local particles are sent to and
    /// refreshed from which process, each list in id order (the order both sides agree on).
    /// `order` is the build's column order.
    pub(crate) fn index(&mut self, particles: &Particles, order: CellOrder<'_>) {
        let rank = self.rank();
        let reaches: Vec<Range<usize>> = (0..self.size()).map(|r| self.reach(r)).collect();
        for list in self.send.iter_mut().chain(self.receive.iter_mut()) {
            list.clear();
        }
        for c in 0..order.n_columns() {
            let owner = self.slabs.slab_of_column(c);
            for &i in order.column(c) {
                if owner == rank {
                    for (r, reach) in reaches.iter().enumerate() {
                        if r != rank && reach.contains(&c) {
                            self.send[r].push(i);
                        }
                    }
                } else {
                    self.receive[owner].push(i);
                }
            }
        }
        for list in self.send.iter_mut().chain(self.receive.iter_mut()) {
            list.sort_unstable_by_key(|&i| particles.id[i as usize]);
        }
    }

    /// Overwrites every halo copy with its owner's values (the start of a step without a
    /// repartition).
    pub(crate) fn refresh(&mut self, particles: &mut Particles) -> Result<(), RecordError> {
        let started = Instant::now();
        self.timing.n_refreshes += 1;
        for (out, list) in self.outgoing.iter_mut().zip(&self.send) {
            out.clear();
            for &i in list {
                particles.encode(i as usize, out);
            }
        }
        let len = particles.record_len();
        for (into, list) in self.incoming.iter_mut().zip(&self.receive) {
            into.resize(list.len() * len, 0);
        }
        self.processes.exchange_known(&self.outgoing, &mut self.incoming);
        for (records, list) in self.incoming.iter().zip(&self.receive) {
            particles.overwrite_records(list, records)?;
        }
        self.timing.halo_refresh_seconds += started.elapsed().as_secs_f64();
        Ok(())
    }

    /// Overwrites every halo copy's entry of `values` (one per local particle) with its owner's:
    /// what an implicit solve's product reads of its neighbours.
    pub(crate) fn refresh_values<T: Unknown>(&mut self, values: &mut [T]) {
        let started = Instant::now();
        for (out, list) in self.outgoing.iter_mut().zip(&self.send) {
            out.clear();
            for &i in list {
                for m in 0..T::N {
                    out.extend_from_slice(&values[i as usize].get(m).to_le_bytes());
                }
            }
        }
        for (into, list) in self.incoming.iter_mut().zip(&self.receive) {
            into.resize(list.len() * 8 * T::N, 0);
        }
        self.processes.exchange_known(&self.outgoing, &mut self.incoming);
        for (bytes, list) in self.incoming.iter().zip(&self.receive) {
            assert_eq!(bytes.len(), list.len() * 8 * T::N, "halo lists out of step between processes");
            for (&i, entry) in list.iter().zip(bytes.chunks_exact(8 * T::N)) {
                let mut c = [0.0; 2];
                for (m, v) in c.iter_mut().take(T::N).enumerate() {
                    *v = Real::from_le_bytes(entry[8 * m..8 * m + 8].try_into().expect("8 bytes"));
                }
                values[i as usize] = T::from_components(c);
            }
        }
        self.timing.solve_refresh_seconds += started.elapsed().as_secs_f64();
    }

    /// Every process's particles of its slab (by the column of their position) gathered on
    /// rank 0 in id order, each with its `built_at` entry; `None` on the other ranks.
    pub(crate) fn gather_on_first(
        &mut self,
        particles: &Particles,
        built_at: &[Vec2],
        search: &NeighbourSearch,
    ) -> Result<Option<(Particles, Vec<Vec2>)>, RecordError> {
        let started = Instant::now();
        let own = self.own_columns();
        for out in &mut self.outgoing {
            out.clear();
        }
        for i in 0..particles.len() {
            if own.contains(&search.column_of(particles.position[i])) {
                let out = &mut self.outgoing[0];
                particles.encode(i, out);
                let at = built_at.get(i).copied().unwrap_or(particles.position[i]);
                out.extend_from_slice(&at.x.to_le_bytes());
                out.extend_from_slice(&at.y.to_le_bytes());
            }
        }
        self.processes.exchange(&self.outgoing, &mut self.incoming);
        if self.rank() != 0 {
            self.timing.output_gather_seconds += started.elapsed().as_secs_f64();
            return Ok(None);
        }
        let mut all = particles.empty_like();
        let mut at = Vec::new();
        let len = particles.record_len() + 16;
        for records in &self.incoming {
            for record in records.chunks(len) {
                read_record(&mut all, &mut at, record, true)?;
            }
        }
        let mut order: Vec<u32> = (0..all.len() as u32).collect();
        order.sort_unstable_by_key(|&i| all.id[i as usize]);
        all.permute(&order);
        let at = order.iter().map(|&i| at[i as usize]).collect();
        self.timing.output_gather_seconds += started.elapsed().as_secs_f64();
        Ok(Some((all, at)))
    }

    /// Sends `bytes` from every process to rank 0, which gets them in rank order; the others
    /// get nothing.
    pub(crate) fn gather_bytes(&mut self, bytes: &[u8], into: &mut Vec<Vec<u8>>) {
        for out in &mut self.outgoing {
            out.clear();
        }
        self.outgoing[0].extend_from_slice(bytes);
        self.processes.exchange(&self.outgoing, &mut self.incoming);
        into.clone_from(&self.incoming);
    }

    /// Sends `bytes` of the first process with a non-empty message to every process; the
    /// others' are ignored. Returns the chosen message (empty if none).
    pub(crate) fn first_message(&mut self, bytes: &[u8]) -> Vec<u8> {
        for out in &mut self.outgoing {
            out.clear();
            out.extend_from_slice(bytes);
        }
        self.processes.exchange(&self.outgoing, &mut self.incoming);
        self.incoming.iter().find(|m| !m.is_empty()).cloned().unwrap_or_default()
    }
}

/// Appends one record (with its build position after it when `with_built_at`) to `particles`
/// and `built_at`.
fn read_record(
    particles: &mut Particles,
    built_at: &mut Vec<Vec2>,
    record: &[u8],
    with_built_at: bool,
) -> Result<(), RecordError> {
    let len = particles.record_len();
    if record.len() != len + if with_built_at { 16 } else { 0 } {
        return Err(RecordError::Length { bytes: record.len(), record: len });
    }
    particles.push_records(&record[..len])?;
    if with_built_at {
        let real = |k: usize| Real::from_le_bytes(record[k..k + 8].try_into().expect("8 bytes"));
        built_at.push(Vec2::new(real(len), real(len + 8)));
    }
    Ok(())
}

/// Sorts a store by id (the order of frames and of a gathered state).
pub(crate) fn sort_by_id(particles: &mut Particles) {
    let mut order: Vec<u32> = (0..particles.len() as u32).collect();
    order.sort_unstable_by_key(|&i| particles.id[i as usize]);
    particles.permute(&order);
}

/// The PPE's view of the split: its sums and halo refreshes are the split's.
impl Spread for Split {
    fn own_columns(&self) -> Range<usize> {
        Split::own_columns(self)
    }

    fn column_sums(&mut self, partials: &[Real], width: usize, sums: &mut [Real]) {
        Split::column_sums(self, partials, width, sums);
    }

    fn max(&mut self, local: Real) -> Real {
        Split::max(self, local)
    }

    fn refresh(&mut self, values: &mut [Real]) {
        self.refresh_values(values);
    }
}
