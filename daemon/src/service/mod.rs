//! `rigd serve`: the daemon itself. One long-running process owns the rig and the database,
//! runs one campaign at a time on the CLI's runner, and serves the HTTP API, the live stream and
//! the dashboard of the `rig-web` crate, whose traits [`Service`] implements.
//!
//! State flows one way: the bench (through its [`BenchTap`](crate::procedure::tap::BenchTap))
//! and the runner (through its progress and operator) hand what happens to [`live::Live`],
//! which keeps the status snapshot and publishes live events on the hub; the web layer only
//! reads the snapshot and subscribes to the hub. Nothing the web does can hold the acquisition
//! up: each live client has its own bounded queue and is dropped, told so, when it falls behind.
//!
//! # Layout
//! - `server.rs`: [`ServeConfig`] and [`run`]: open the store (offering campaigns a dead
//!   process left running for resume), the token, bind, print `listening on http://ADDR`, serve,
//!   shut down.
//! - `rig.rs`: [`RigSpec`], the rig the server drives and how a campaign's bench is built.
//! - `state.rs`: the job slot (one campaign at a time), the STOP flag and motor handles, the
//!   status snapshot.
//! - `jobs.rs`: campaign jobs on threads of their own: set-up, the runner's control, operator
//!   (the load prompt) and progress.
//! - `live.rs`: the bench's tap and the publisher of live events (decimated acceleration,
//!   spectrum, displacement, balance, rate; state, prompts, alarms).
//! - `replay.rs`: `--rig replay PATH`: the capture played into the live view at `--speed`.
//! - `backend.rs`: the web crate's traits over the snapshot, the store and the jobs.
//! - `twins.rs`: the twins alongside campaigns, held beyond their jobs.
//! - `token.rs`: the API token file (made at the first start, mode 0600).
//! - `logging.rs`: the `tracing` subscriber (human or JSON, `RUST_LOG`).

mod backend;
pub mod jobs;
pub mod live;
pub mod logging;
pub mod replay;
pub mod rig;
mod server;
pub mod state;
pub mod token;
pub mod twins;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

pub use logging::LogFormat;
pub use rig::RigSpec;
pub use server::{run, ServeConfig, EXIT_WITHIN};

use crate::shutdown::Shutdown;
use crate::store::Store;
use live::Live;
use state::Job;

/// The server's backend: what the router serves.
pub struct Service {
    rig: RigSpec,
    db_path: PathBuf,
    live: Arc<Live>,
    slot: Arc<Mutex<Option<Job>>>,
    /// The connection reads go through.
    reads: Arc<Mutex<Store>>,
    /// The connection control requests are written through.
    writes: Arc<Mutex<Store>>,
    /// The process's shutdown.
    shutdown: Shutdown,
    /// The twins alongside campaigns.
    twins: Arc<twins::Twins>,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("rig", &self.rig.describe())
            .field("db_path", &self.db_path)
            .finish_non_exhaustive()
    }
}

impl Service {
    /// A backend for `rig` over the database at `db_path` (opened twice: reads, writes),
    /// publishing into `live`.
    pub fn new(
        rig: RigSpec,
        db_path: PathBuf,
        live: Arc<Live>,
        shutdown: Shutdown,
    ) -> Result<Self, String> {
        let open = || Store::open(&db_path).map_err(|e| e.to_string());
        Ok(Self {
            reads: Arc::new(Mutex::new(open()?)),
            writes: Arc::new(Mutex::new(open()?)),
            rig,
            db_path,
            live,
            slot: Arc::new(Mutex::new(None)),
            shutdown,
            twins: Arc::default(),
        })
    }

    /// What a job needs.
    fn jobs(&self) -> jobs::Context {
        jobs::Context {
            rig: self.rig.clone(),
            db_path: self.db_path.clone(),
            live: Arc::clone(&self.live),
            slot: Arc::clone(&self.slot),
            shutdown: self.shutdown.clone(),
            twins: Arc::clone(&self.twins),
        }
    }
}
