//! Structure-of-arrays particle store.

use serde::{Deserialize, Serialize};
use silt_math::{Real, Vec2};

/// What a particle is: moving fluid, the first layer of a wall, or a dummy layer behind it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Kind {
    /// A moving particle of water or sediment.
    Fluid = 0,
    /// A boundary particle of the first wall layer: it carries pressure.
    Wall = 1,
    /// A boundary particle behind the wall layer: it completes the number density, and carries a
    /// pressure only where the pressure method extrapolates the fluid's onto every boundary layer.
    Dummy = 2,
}

impl Kind {
    /// True for wall and dummy particles.
    #[inline]
    pub fn is_boundary(self) -> bool {
        !matches!(self, Kind::Fluid)
    }
}

/// Stable identity of a particle, unchanged by reordering and removal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ParticleId(pub u64);

/// Index of the material (phase) a particle belongs to, into the scene's list of fluids.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct PhaseId(pub u16);

/// Index of the solid body (wall or gate) a boundary particle belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct BodyId(pub u32);

impl BodyId {
    /// The body index of fluid particles.
    pub const NONE: BodyId = BodyId(u32::MAX);
}

/// Everything needed to add one particle.
#[derive(Clone, Copy, Debug)]
pub struct NewParticle {
    /// Fluid, wall or dummy.
    pub kind: Kind,
    /// Material index.
    pub phase: PhaseId,
    /// Solid body of a boundary particle, [`BodyId::NONE`] for fluid.
    pub body: BodyId,
    /// Position [m].
    pub position: Vec2,
    /// Velocity [m/s].
    pub velocity: Vec2,
    /// Rest density [kg/m³].
    pub density: Real,
    /// Dynamic viscosity [Pa·s].
    pub viscosity: Real,
    /// Passive marker for visualisation (0: none; e.g. alternating layers 1 and 2).
    pub tracer: u8,
}

/// Particles as structure of arrays: column `k` of every field belongs to the same particle.
///
/// The columns are public for reading and for per-particle updates; the number of particles and
/// their order change only through [`push`](Self::push), [`retain`](Self::retain) and
/// [`permute`](Self::permute), which keep every column in step.
#[derive(Clone, Debug, Default)]
pub struct Particles {
    /// Stable ids.
    pub id: Vec<ParticleId>,
    /// Fluid, wall or dummy.
    pub kind: Vec<Kind>,
    /// Material index.
    pub phase: Vec<PhaseId>,
    /// Solid body of boundary particles.
    pub body: Vec<BodyId>,
    /// Position [m].
    pub position: Vec<Vec2>,
    /// Velocity [m/s].
    pub velocity: Vec<Vec2>,
    /// Pressure [Pa].
    pub pressure: Vec<Real>,
    /// Rest density [kg/m³].
    pub density: Vec<Real>,
    /// Dynamic viscosity [Pa·s] (effective viscosity for non-Newtonian materials).
    pub viscosity: Vec<Real>,
    /// Particle number density n (dimensionless, MPS).
    pub number_density: Vec<Real>,
    /// The number density a weakly compressible run with the continuity equation turns into
    /// pressure: carried by that equation for fluid, the positions' value for boundary particles
    /// (NaN until first set). Empty, costing nothing, unless the store
    /// [carries it](Self::carry_evolved_number_density).
    pub evolved_number_density: Vec<Real>,
    /// Whether `evolved_number_density` is carried (one entry per particle) or left empty.
    carries_evolved: bool,
    /// Solid volume fraction φ of a sediment with pore pressure and dilatancy (NaN until set,
    /// 0 for other particles). Empty unless the store [carries the pore
    /// state](Self::carry_pore_state).
    pub solid_fraction: Vec<Real>,
    /// Excess pore pressure of a sediment's interstitial liquid above its hydrostatic value
    /// [Pa] (0 for other particles). Empty unless the pore state is carried.
    pub pore_pressure: Vec<Real>,
    /// Whether `solid_fraction` and `pore_pressure` are carried.
    carries_pore: bool,
    /// Passive marker carried with the particle (0: none), for showing internal deformation.
    pub tracer: Vec<u8>,
    next_id: u64,
    scratch: Scratch,
}

/// Bytes of a record's fixed part: id, kind, tracer, phase, body and eight reals.
const RECORD_BASE: usize = 8 + 1 + 1 + 2 + 4 + 8 * 8;

/// A particle record that does not fit the store it is read into.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RecordError {
    /// The bytes are not whole records of this store's layout.
    #[error("{bytes} bytes are not whole particle records of {record} bytes (the stores carry different columns)")]
    Length {
        /// Bytes received.
        bytes: usize,
        /// Bytes of one record.
        record: usize,
    },
    /// A byte that is no particle kind.
    #[error("particle record with kind {0}, not 0 (fluid), 1 (wall) or 2 (dummy)")]
    Kind(u8),
    /// A record for another particle than the one it was to overwrite.
    #[error("particle record for id {found} where id {expected} was expected (halo lists out of step)")]
    Id {
        /// The id in the store.
        expected: u64,
        /// The id in the record.
        found: u64,
    },
}

/// One particle record, read.
struct Record {
    id: ParticleId,
    kind: Kind,
    tracer: u8,
    phase: PhaseId,
    body: BodyId,
    position: Vec2,
    velocity: Vec2,
    /// Pressure, density, viscosity, number density.
    reals: [Real; 4],
    evolved: Real,
    pore: (Real, Real),
}

impl Record {
    fn read(bytes: &[u8], evolved: bool, pore: bool) -> Result<Record, RecordError> {
        let u64_at = |k: usize| u64::from_le_bytes(bytes[k..k + 8].try_into().expect("8 bytes"));
        let real_at = |k: usize| Real::from_bits(u64_at(k));
        let kind = match bytes[8] {
            0 => Kind::Fluid,
            1 => Kind::Wall,
            2 => Kind::Dummy,
            other => return Err(RecordError::Kind(other)),
        };
        let phase = PhaseId(u16::from_le_bytes([bytes[10], bytes[11]]));
        let body = BodyId(u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")));
        let real = |k: usize| real_at(16 + 8 * k);
        let extra = RECORD_BASE;
        Ok(Record {
            id: ParticleId(u64_at(0)),
            kind,
            tracer: bytes[9],
            phase,
            body,
            position: Vec2::new(real(0), real(1)),
            velocity: Vec2::new(real(2), real(3)),
            reals: [real(4), real(5), real(6), real(7)],
            evolved: if evolved { real_at(extra) } else { Real::NAN },
            pore: if pore {
                let at = extra + 8 * usize::from(evolved);
                (real_at(at), real_at(at + 8))
            } else {
                (Real::NAN, 0.0)
            },
        })
    }
}

/// Reused buffers for [`Particles::permute`], so that reordering does not allocate in steady
/// state: the columns are permuted in place, so one flag per particle is all it needs.
#[derive(Clone, Debug, Default)]
struct Scratch {
    /// Which slots a cycle of the permutation has already filled.
    done: Vec<bool>,
    /// The kept indices of a [`Particles::retain`].
    order: Vec<u32>,
}

/// `column[k] = old column[order[k]]` for every `k`, in place, where `order` is either strictly
/// increasing (a subset kept in order: a forward compaction) or a permutation of every index
/// (followed cycle by cycle, `done` marking the slots filled).
fn gather<T: Copy>(column: &mut Vec<T>, done: &mut Vec<bool>, order: &[u32], increasing: bool) {
    if increasing {
        for (k, &from) in order.iter().enumerate() {
            column[k] = column[from as usize];
        }
        column.truncate(order.len());
        return;
    }
    done.clear();
    done.resize(order.len(), false);
    for start in 0..order.len() {
        if done[start] {
            continue;
        }
        let first = column[start];
        let mut k = start;
        loop {
            done[k] = true;
            let from = order[k] as usize;
            if from == start {
                column[k] = first;
                break;
            }
            column[k] = column[from];
            k = from;
        }
    }
}

impl Particles {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of particles.
    #[inline]
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// True when the store holds no particle.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Adds a particle with a fresh id, zero pressure and zero number density (the evolved one,
    /// when carried, NaN: not yet set; with the pore state, a NaN solid fraction and no excess
    /// pore pressure); returns its id.
    pub fn push(&mut self, p: NewParticle) -> ParticleId {
        let id = ParticleId(self.next_id);
        self.next_id += 1;
        self.id.push(id);
        self.kind.push(p.kind);
        self.phase.push(p.phase);
        self.body.push(p.body);
        self.position.push(p.position);
        self.velocity.push(p.velocity);
        self.pressure.push(0.0);
        self.density.push(p.density);
        self.viscosity.push(p.viscosity);
        self.number_density.push(0.0);
        if self.carries_evolved {
            self.evolved_number_density.push(Real::NAN);
        }
        if self.carries_pore {
            self.solid_fraction.push(Real::NAN);
            self.pore_pressure.push(0.0);
        }
        self.tracer.push(p.tracer);
        id
    }

    /// Keeps the particles for which `keep(index)` is true, in their current order.
    pub fn retain(&mut self, mut keep: impl FnMut(usize) -> bool) {
        // Outflow removes particles every few steps: the index list is reused scratch.
        let mut kept = std::mem::take(&mut self.scratch.order);
        kept.clear();
        kept.extend((0..self.len()).filter(|&k| keep(k)).map(|k| k as u32));
        if kept.len() != self.len() {
            self.permute(&kept);
        }
        self.scratch.order = kept;
    }

    /// Reorders (and possibly shrinks) the store: new particle `k` is old particle `order[k]`.
    /// `order` is either strictly increasing (particles removed, the rest kept in order) or a
    /// permutation of every index (a reordering); the columns are permuted in place.
    ///
    /// # Panics
    /// If `order` is neither (an entry out of range, repeated, or a reordering that also drops
    /// particles): a programming error, not an input error.
    pub fn permute(&mut self, order: &[u32]) {
        let n = self.len();
        let increasing = order.windows(2).all(|w| w[0] < w[1]) && order.last().is_none_or(|&k| (k as usize) < n);
        if !increasing {
            let done = &mut self.scratch.done;
            done.clear();
            done.resize(n, false);
            let full = order.len() == n
                && order.iter().all(|&k| (k as usize) < n && !std::mem::replace(&mut done[k as usize], true));
            assert!(full, "permute: the order is neither increasing nor a permutation of all {n} particles");
        }
        let done = &mut self.scratch.done;
        gather(&mut self.id, done, order, increasing);
        gather(&mut self.kind, done, order, increasing);
        gather(&mut self.phase, done, order, increasing);
        gather(&mut self.body, done, order, increasing);
        gather(&mut self.position, done, order, increasing);
        gather(&mut self.velocity, done, order, increasing);
        gather(&mut self.pressure, done, order, increasing);
        gather(&mut self.density, done, order, increasing);
        gather(&mut self.viscosity, done, order, increasing);
        gather(&mut self.number_density, done, order, increasing);
        if self.carries_evolved {
            gather(&mut self.evolved_number_density, done, order, increasing);
        }
        if self.carries_pore {
            gather(&mut self.solid_fraction, done, order, increasing);
            gather(&mut self.pore_pressure, done, order, increasing);
        }
        gather(&mut self.tracer, done, order, increasing);
    }

    /// Bytes of one particle's record ([`encode`](Self::encode)) in this store's layout: every
    /// column, the optional ones when carried.
    pub fn record_len(&self) -> usize {
        RECORD_BASE + 8 * (usize::from(self.carries_evolved) + 2 * usize::from(self.carries_pore))
    }

    /// Appends particle `i`'s record, every column in little-endian bytes, to `out`: what a
    /// split run sends another process for a halo copy or a migration.
    pub fn encode(&self, i: usize, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.id[i].0.to_le_bytes());
        out.push(self.kind[i] as u8);
        out.push(self.tracer[i]);
        out.extend_from_slice(&self.phase[i].0.to_le_bytes());
        out.extend_from_slice(&self.body[i].0.to_le_bytes());
        let mut real = |v: Real| out.extend_from_slice(&v.to_le_bytes());
        for v in [
            self.position[i].x,
            self.position[i].y,
            self.velocity[i].x,
            self.velocity[i].y,
            self.pressure[i],
            self.density[i],
            self.viscosity[i],
            self.number_density[i],
        ] {
            real(v);
        }
        if self.carries_evolved {
            real(self.evolved_number_density[i]);
        }
        if self.carries_pore {
            real(self.solid_fraction[i]);
            real(self.pore_pressure[i]);
        }
    }

    /// Appends the particles of `records` (whole records of [`encode`](Self::encode), from a
    /// store with the same optional columns), keeping their ids. Returns how many it added.
    pub fn push_records(&mut self, records: &[u8]) -> Result<usize, RecordError> {
        let len = self.record_len();
        if !records.len().is_multiple_of(len) {
            return Err(RecordError::Length { bytes: records.len(), record: len });
        }
        for record in records.chunks_exact(len) {
            let fields = Record::read(record, self.carries_evolved, self.carries_pore)?;
            self.id.push(fields.id);
            self.kind.push(fields.kind);
            self.tracer.push(fields.tracer);
            self.phase.push(fields.phase);
            self.body.push(fields.body);
            self.position.push(fields.position);
            self.velocity.push(fields.velocity);
            self.pressure.push(fields.reals[0]);
            self.density.push(fields.reals[1]);
            self.viscosity.push(fields.reals[2]);
            self.number_density.push(fields.reals[3]);
            if self.carries_evolved {
                self.evolved_number_density.push(fields.evolved);
            }
            if self.carries_pore {
                self.solid_fraction.push(fields.pore.0);
                self.pore_pressure.push(fields.pore.1);
            }
            self.next_id = self.next_id.max(fields.id.0 + 1);
        }
        Ok(records.len() / len)
    }

    /// Overwrites the particles at `indices` from `records`, one record each in the same order,
    /// each record's id that of the particle it overwrites (a halo refresh).
    pub fn overwrite_records(&mut self, indices: &[u32], records: &[u8]) -> Result<(), RecordError> {
        let len = self.record_len();
        if records.len() != indices.len() * len {
            return Err(RecordError::Length { bytes: records.len(), record: len });
        }
        for (&i, record) in indices.iter().zip(records.chunks_exact(len)) {
            let i = i as usize;
            let fields = Record::read(record, self.carries_evolved, self.carries_pore)?;
            if fields.id != self.id[i] {
                return Err(RecordError::Id { expected: self.id[i].0, found: fields.id.0 });
            }
            self.kind[i] = fields.kind;
            self.tracer[i] = fields.tracer;
            self.phase[i] = fields.phase;
            self.body[i] = fields.body;
            self.position[i] = fields.position;
            self.velocity[i] = fields.velocity;
            self.pressure[i] = fields.reals[0];
            self.density[i] = fields.reals[1];
            self.viscosity[i] = fields.reals[2];
            self.number_density[i] = fields.reals[3];
            if self.carries_evolved {
                self.evolved_number_density[i] = fields.evolved;
            }
            if self.carries_pore {
                self.solid_fraction[i] = fields.pore.0;
                self.pore_pressure[i] = fields.pore.1;
            }
        }
        Ok(())
    }

    /// An empty store with this one's optional columns and id counter (to be filled from
    /// records).
    pub fn empty_like(&self) -> Particles {
        Particles {
            carries_evolved: self.carries_evolved,
            carries_pore: self.carries_pore,
            next_id: self.next_id,
            ..Particles::default()
        }
    }

    /// The id the next [`push`](Self::push) will give (one past every id ever given).
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    /// Sets the id the next push gives, for a store whose columns were filled directly (a
    /// checkpoint being read). Returns false, changing nothing, if `next_id` is not above every
    /// id in the store, which would let a new particle reuse an id.
    pub fn set_next_id(&mut self, next_id: u64) -> bool {
        if self.id.iter().any(|id| id.0 >= next_id) {
            return false;
        }
        self.next_id = next_id;
        true
    }

    /// Carries the evolved number density from now on: the column gets one entry per particle,
    /// NaN (not yet set) for those it did not have. Only a run with the continuity equation
    /// needs it; the others save its 8 bytes per particle (16 with the last good columns).
    pub fn carry_evolved_number_density(&mut self) {
        self.carries_evolved = true;
        self.evolved_number_density.resize(self.len(), Real::NAN);
    }

    /// Stops carrying the evolved number density and frees its column.
    pub fn drop_evolved_number_density(&mut self) {
        self.carries_evolved = false;
        self.evolved_number_density = Vec::new();
    }

    /// Whether the evolved number density is carried (see
    /// [`carry_evolved_number_density`](Self::carry_evolved_number_density)).
    pub fn carries_evolved_number_density(&self) -> bool {
        self.carries_evolved
    }

    /// Carries the solid fraction and the excess pore pressure from now on (a sediment with
    /// pore pressure and dilatancy): NaN and 0 for the particles the columns did not have. The
    /// other runs save their 16 bytes per particle.
    pub fn carry_pore_state(&mut self) {
        self.carries_pore = true;
        self.solid_fraction.resize(self.len(), Real::NAN);
        self.pore_pressure.resize(self.len(), 0.0);
    }

    /// Stops carrying the pore state and frees its columns.
    pub fn drop_pore_state(&mut self) {
        self.carries_pore = false;
        self.solid_fraction = Vec::new();
        self.pore_pressure = Vec::new();
    }

    /// Whether the pore state is carried (see [`carry_pore_state`](Self::carry_pore_state)).
    pub fn carries_pore_state(&self) -> bool {
        self.carries_pore
    }

    /// True when every column has one entry per particle (a store filled column by column); the
    /// evolved number density and the pore state have one per particle when carried and none
    /// otherwise.
    pub fn columns_consistent(&self) -> bool {
        let n = self.id.len();
        let evolved = if self.carries_evolved { n } else { 0 };
        let pore = if self.carries_pore { n } else { 0 };
        self.evolved_number_density.len() == evolved
            && self.solid_fraction.len() == pore
            && self.pore_pressure.len() == pore
            && [
                self.kind.len(),
                self.phase.len(),
                self.body.len(),
                self.position.len(),
                self.velocity.len(),
                self.pressure.len(),
                self.density.len(),
                self.viscosity.len(),
                self.number_density.len(),
                self.tracer.len(),
            ]
            .iter()
            .all(|&len| len == n)
    }

    /// Number of particles of the given kind.
    pub fn count(&self, kind: Kind) -> usize {
        self.kind.iter().filter(|&&k| k == kind).count()
    }

    /// Gives back the columns' spare capacity (a store filled particle by particle holds up to
    /// twice its length): for a store that is now as large as it will stay, or that grows only
    /// at open boundaries, where the columns then grow again as needed.
    pub fn shrink_to_fit(&mut self) {
        self.id.shrink_to_fit();
        self.kind.shrink_to_fit();
        self.phase.shrink_to_fit();
        self.body.shrink_to_fit();
        self.position.shrink_to_fit();
        self.velocity.shrink_to_fit();
        self.pressure.shrink_to_fit();
        self.density.shrink_to_fit();
        self.viscosity.shrink_to_fit();
        self.number_density.shrink_to_fit();
        self.evolved_number_density.shrink_to_fit();
        self.solid_fraction.shrink_to_fit();
        self.pore_pressure.shrink_to_fit();
        self.tracer.shrink_to_fit();
    }

    /// Approximate heap bytes held per particle by the columns (capacity, not length).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        self.id.capacity() * size_of::<ParticleId>()
            + (self.kind.capacity() + self.tracer.capacity()) * size_of::<u8>()
            + self.phase.capacity() * size_of::<PhaseId>()
            + self.body.capacity() * size_of::<BodyId>()
            + (self.position.capacity() + self.velocity.capacity()) * size_of::<Vec2>()
            + (self.pressure.capacity()
                + self.density.capacity()
                + self.viscosity.capacity()
                + self.number_density.capacity()
                + self.evolved_number_density.capacity()
                + self.solid_fraction.capacity()
                + self.pore_pressure.capacity())
                * size_of::<Real>()
            + self.scratch.done.capacity()
            + self.scratch.order.capacity() * size_of::<u32>()
    }
}

/// The columns of a [`Particles`] store that a time step changes once its particle set is fixed:
/// positions, velocities, pressures, viscosities, number densities and the optional columns
/// (the evolved number density, the solid fraction and pore pressure). Kept at the start of a
/// step and put back if the step fails, it costs 56 bytes per particle (without the optional
/// columns) where a whole copy of the store costs 78: the ids, kinds, phases, bodies, rest densities and tracers change only
/// with the particle set (open boundaries, removed bodies, reordering), which a step changes
/// before it [captures](Self::capture), never after.
#[derive(Clone, Debug, Default)]
pub struct StepSnapshot {
    position: Vec<Vec2>,
    velocity: Vec<Vec2>,
    pressure: Vec<Real>,
    viscosity: Vec<Real>,
    number_density: Vec<Real>,
    evolved_number_density: Vec<Real>,
    solid_fraction: Vec<Real>,
    pore_pressure: Vec<Real>,
}

impl StepSnapshot {
    /// An empty snapshot.
    pub fn new() -> Self {
        Self::default()
    }

    /// Keeps the changing columns of `particles`, reusing this snapshot's allocations.
    pub fn capture(&mut self, particles: &Particles) {
        self.position.clone_from(&particles.position);
        self.velocity.clone_from(&particles.velocity);
        self.pressure.clone_from(&particles.pressure);
        self.viscosity.clone_from(&particles.viscosity);
        self.number_density.clone_from(&particles.number_density);
        self.evolved_number_density.clone_from(&particles.evolved_number_density);
        self.solid_fraction.clone_from(&particles.solid_fraction);
        self.pore_pressure.clone_from(&particles.pore_pressure);
    }

    /// Puts the captured columns back into `particles` (by exchange: the snapshot then holds
    /// the columns it replaced). The store must hold the particles it held at the
    /// [capture](Self::capture), in the same order; a store of another length is refused,
    /// unchanged.
    pub fn restore(&mut self, particles: &mut Particles) -> Result<(), SnapshotMismatch> {
        if self.position.len() != particles.len() {
            return Err(SnapshotMismatch { captured: self.position.len(), present: particles.len() });
        }
        std::mem::swap(&mut self.position, &mut particles.position);
        std::mem::swap(&mut self.velocity, &mut particles.velocity);
        std::mem::swap(&mut self.pressure, &mut particles.pressure);
        std::mem::swap(&mut self.viscosity, &mut particles.viscosity);
        std::mem::swap(&mut self.number_density, &mut particles.number_density);
        std::mem::swap(&mut self.evolved_number_density, &mut particles.evolved_number_density);
        std::mem::swap(&mut self.solid_fraction, &mut particles.solid_fraction);
        std::mem::swap(&mut self.pore_pressure, &mut particles.pore_pressure);
        Ok(())
    }

    /// Heap bytes held (the capacity of every column).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        (self.position.capacity() + self.velocity.capacity()) * size_of::<Vec2>()
            + (self.pressure.capacity()
                + self.viscosity.capacity()
                + self.number_density.capacity()
                + self.evolved_number_density.capacity()
                + self.solid_fraction.capacity()
                + self.pore_pressure.capacity())
                * size_of::<Real>()
    }
}

/// A [`StepSnapshot`] restored into a store whose particle set has changed since the capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("a step snapshot of {captured} particles cannot be restored into a store of {present}")]
pub struct SnapshotMismatch {
    /// Particles at the capture.
    pub captured: usize,
    /// Particles in the store.
    pub present: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_math::vec2;

    fn fluid_at(x: Real) -> NewParticle {
        NewParticle {
            kind: Kind::Fluid,
            phase: PhaseId(0),
            body: BodyId::NONE,
            position: vec2(x, 0.0),
            velocity: vec2(0.0, x),
            density: 1000.0,
            viscosity: 1e-3,
            tracer: (x as u8) % 2,
        }
    }

    #[test]
    fn ids_follow_permutation_and_removal() {
        let mut p = Particles::new();
        for k in 0..5 {
            p.push(fluid_at(k as Real));
        }
        p.pressure = vec![0.0, 10.0, 20.0, 30.0, 40.0];
        p.permute(&[4, 2, 0, 3, 1]);
        assert_eq!(p.id.iter().map(|i| i.0).collect::<Vec<_>>(), vec![4, 2, 0, 3, 1]);
        assert_eq!(p.pressure, vec![40.0, 20.0, 0.0, 30.0, 10.0]);
        assert_eq!(p.tracer, vec![0, 0, 0, 1, 1]);
        assert_eq!(p.velocity[0].y, 4.0);
        p.retain(p_is_even);
        fn p_is_even(k: usize) -> bool {
            k.is_multiple_of(2)
        }
        assert_eq!(p.id.iter().map(|i| i.0).collect::<Vec<_>>(), vec![4, 0, 1]);
        assert_eq!(p.position.iter().map(|x| x.x).collect::<Vec<_>>(), vec![4.0, 0.0, 1.0]);
        // New particles never reuse an id.
        let id = p.push(fluid_at(9.0));
        assert_eq!(id, ParticleId(5));
        assert_eq!(p.len(), 4);
        // A long cycle and fixed points, in place.
        p.permute(&[1, 2, 3, 0]);
        assert_eq!(p.id.iter().map(|i| i.0).collect::<Vec<_>>(), vec![0, 1, 5, 4]);
        p.permute(&[0, 1, 2, 3]);
        assert_eq!(p.id.iter().map(|i| i.0).collect::<Vec<_>>(), vec![0, 1, 5, 4]);
    }

    #[test]
    fn the_pore_state_is_carried_only_when_asked_for() {
        let mut p = Particles::new();
        for x in [0.0, 1.0] {
            p.push(fluid_at(x));
        }
        assert!(p.solid_fraction.is_empty() && p.pore_pressure.is_empty() && p.columns_consistent());
        p.carry_pore_state();
        assert!(p.solid_fraction.iter().all(|f| f.is_nan()) && p.pore_pressure == vec![0.0, 0.0]);
        p.solid_fraction = vec![0.55, 0.6];
        p.pore_pressure = vec![10.0, -20.0];
        p.push(fluid_at(2.0));
        assert!(p.solid_fraction[2].is_nan() && p.pore_pressure[2] == 0.0 && p.columns_consistent());
        p.permute(&[2, 0, 1]);
        assert_eq!(&p.solid_fraction[1..], &[0.55, 0.6]);
        assert_eq!(p.pore_pressure, vec![0.0, 10.0, -20.0]);
        p.retain(|k| k != 1);
        assert_eq!(p.pore_pressure, vec![0.0, -20.0]);
        p.drop_pore_state();
        assert!(p.solid_fraction.is_empty() && p.columns_consistent());
    }

    #[test]
    fn a_step_snapshot_puts_back_the_columns_a_step_changes() {
        let mut p = Particles::new();
        for k in 0..4 {
            p.push(fluid_at(k as Real));
        }
        p.carry_pore_state();
        p.pore_pressure = vec![1.0, 2.0, 3.0, 4.0];
        p.pressure = vec![10.0, 20.0, 30.0, 40.0];
        let before = p.clone();
        let mut snapshot = StepSnapshot::new();
        snapshot.capture(&p);
        // What a step changes: positions, velocities, pressures, viscosities, number densities
        // and the optional columns.
        for i in 0..p.len() {
            p.position[i] += vec2(0.5, -0.25);
            p.velocity[i] = vec2(i as Real, 1.0);
            p.pressure[i] = Real::NAN;
            p.viscosity[i] = 7.0;
            p.number_density[i] = 3.0;
            p.pore_pressure[i] = -1.0;
        }
        snapshot.restore(&mut p).unwrap();
        assert_eq!(format!("{p:?}"), format!("{before:?}"));
        assert!(p.columns_consistent());
        assert!(snapshot.heap_bytes() >= 4 * (2 * 16 + 4 * 8));
        // A store whose particle set changed since the capture is refused, untouched.
        snapshot.capture(&p);
        p.push(fluid_at(9.0));
        let grown = format!("{p:?}");
        assert_eq!(snapshot.restore(&mut p), Err(SnapshotMismatch { captured: 4, present: 5 }));
        assert_eq!(format!("{p:?}"), grown);
    }

    #[test]
    fn the_evolved_number_density_is_carried_only_when_asked_for() {
        let mut p = Particles::new();
        for k in 0..3 {
            p.push(fluid_at(k as Real));
        }
        assert!(p.evolved_number_density.is_empty() && p.columns_consistent());
        p.carry_evolved_number_density();
        assert_eq!(p.evolved_number_density.len(), 3);
        assert!(p.evolved_number_density.iter().all(|n| n.is_nan()));
        p.evolved_number_density = vec![1.0, 2.0, 3.0];
        p.push(fluid_at(3.0));
        p.permute(&[3, 2, 1, 0]);
        p.retain(|k| k != 1);
        assert!(p.columns_consistent());
        assert!(p.evolved_number_density[0].is_nan());
        assert_eq!(&p.evolved_number_density[1..], &[2.0, 1.0]);
        // A column of the wrong length is caught.
        p.evolved_number_density.pop();
        assert!(!p.columns_consistent());
        p.drop_evolved_number_density();
        assert!(p.evolved_number_density.is_empty() && p.columns_consistent());
    }

    #[test]
    #[should_panic(expected = "neither increasing nor a permutation")]
    fn a_reordering_that_drops_particles_is_refused() {
        let mut p = Particles::new();
        for k in 0..3 {
            p.push(fluid_at(k as Real));
        }
        p.permute(&[2, 0]);
    }
}
