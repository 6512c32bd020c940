//! [`Processes`] over MPI: rsmpi's world communicator.

use rsmpi::collective::SystemOperation;
use rsmpi::datatype::{Partition, PartitionMut};
use rsmpi::topology::SimpleCommunicator;
use rsmpi::traits::*;
use silt_parallel::Processes;
use std::cell::RefCell;

/// The MPI world of this run. MPI is initialised by [`World::initialize`] and finalised when the
/// value is dropped.
pub struct World {
    world: SimpleCommunicator,
    /// Per-rank counts and displacements of a gather, reused (no allocation per reduction).
    layout: RefCell<(Vec<rsmpi::Count>, Vec<rsmpi::Count>)>,
    /// An exchange's send and receive buffers, counts and displacements, reused.
    exchange: RefCell<ExchangeBuffers>,
    // Declared last, dropped last: finalises MPI after the communicator.
    _universe: rsmpi::environment::Universe,
}

impl World {
    /// Initialises MPI at the thread level `MPI_THREAD_SERIALIZED` (calls from any one thread
    /// at a time: the run's loop moves to a worker of rayon's pool); `None` if MPI was
    /// initialised already in this process or the library cannot give that level.
    pub fn initialize() -> Option<Self> {
        let (universe, level) = rsmpi::initialize_with_threading(rsmpi::Threading::Serialized)?;
        if level < rsmpi::Threading::Serialized {
            return None;
        }
        let world = universe.world();
        Some(Self {
            world,
            layout: RefCell::new((Vec::new(), Vec::new())),
            exchange: RefCell::new(ExchangeBuffers::default()),
            _universe: universe,
        })
    }
}

// SAFETY: the communicator is a handle that MPI lets any thread use at the level
// `MPI_THREAD_SERIALIZED`, which `initialize` insists on, as long as no two threads call at
// once. A `World` is not `Sync` (its buffers are `RefCell`s), so moving it to another thread
// leaves one thread that can call through it.
unsafe impl Send for World {}

/// The flat buffers of an all-to-all of bytes.
#[derive(Default)]
struct ExchangeBuffers {
    send: Vec<u8>,
    send_counts: Vec<rsmpi::Count>,
    send_displacements: Vec<rsmpi::Count>,
    receive: Vec<u8>,
    receive_counts: Vec<rsmpi::Count>,
    receive_displacements: Vec<rsmpi::Count>,
}

/// Running starts of consecutive blocks of the given lengths.
fn displacements(counts: &[rsmpi::Count], into: &mut Vec<rsmpi::Count>) -> rsmpi::Count {
    into.clear();
    let mut start = 0;
    for &count in counts {
        into.push(start);
        start += count;
    }
    start
}

impl Processes for World {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn gather_all(&self, local: &[f64], all: &mut Vec<f64>) {
        let mut layout = self.layout.borrow_mut();
        let (counts, displacements) = &mut *layout;
        counts.resize(self.size(), 0);
        self.world.all_gather_into(&(local.len() as rsmpi::Count), &mut counts[..]);
        let start = self::displacements(counts, displacements);
        all.clear();
        all.resize(start as usize, 0.0);
        let mut partition = PartitionMut::new(&mut all[..], &counts[..], &displacements[..]);
        self.world.all_gather_varcount_into(local, &mut partition);
    }

    fn max(&self, local: f64) -> f64 {
        let mut largest = local;
        self.world.all_reduce_into(&local, &mut largest, SystemOperation::max());
        largest
    }

    fn exchange_known(&self, outgoing: &[Vec<u8>], incoming: &mut [Vec<u8>]) {
        let me = self.rank();
        incoming[me].clone_from(&outgoing[me]);
        // Non-blocking sends to the ranks with something to receive, blocking receives from
        // those with something to send; one message per pair and call (MPI keeps their order).
        // A slab has two neighbours: their pending sends are held inline, with no allocation
        // (a PPE step makes one such exchange per sweep).
        rsmpi::request::scope(|scope| {
            let mut sends: smallvec::SmallVec<[_; 4]> = smallvec::SmallVec::new();
            for (to, out) in outgoing.iter().enumerate() {
                if to != me && !out.is_empty() {
                    let request = self.world.process_at_rank(to as rsmpi::Rank).immediate_send(scope, &out[..]);
                    sends.push(rsmpi::request::WaitGuard::from(request));
                }
            }
            for (from, into) in incoming.iter_mut().enumerate() {
                if from != me && !into.is_empty() {
                    self.world.process_at_rank(from as rsmpi::Rank).receive_into(&mut into[..]);
                }
            }
        });
    }

    fn exchange(&self, outgoing: &[Vec<u8>], incoming: &mut [Vec<u8>]) {
        let mut buffers = self.exchange.borrow_mut();
        let b = &mut *buffers;
        let size = self.size();
        b.send.clear();
        b.send_counts.clear();
        for part in outgoing {
            b.send.extend_from_slice(part);
            b.send_counts.push(part.len() as rsmpi::Count);
        }
        displacements(&b.send_counts, &mut b.send_displacements);
        b.receive_counts.resize(size, 0);
        self.world.all_to_all_into(&b.send_counts[..], &mut b.receive_counts[..]);
        let total = displacements(&b.receive_counts, &mut b.receive_displacements);
        // Never an empty buffer: an empty byte slice's dangling address is 1, which Open MPI
        // takes for MPI_IN_PLACE (and refuses as a receive buffer). The counts say what is used.
        if b.send.is_empty() {
            b.send.push(0);
        }
        b.receive.resize((total as usize).max(1), 0);
        let send = Partition::new(&b.send[..], &b.send_counts[..], &b.send_displacements[..]);
        let mut receive = PartitionMut::new(&mut b.receive[..], &b.receive_counts[..], &b.receive_displacements[..]);
        self.world.all_to_all_varcount_into(&send, &mut receive);
        for (from, into) in incoming.iter_mut().enumerate() {
            let start = b.receive_displacements[from] as usize;
            into.clear();
            into.extend_from_slice(&b.receive[start..start + b.receive_counts[from] as usize]);
        }
    }
}
