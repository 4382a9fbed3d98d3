//! [`run`]: the server's life. At start: open the database (created and migrated as the CLI
//! does), mark the campaigns a dead process left `running` as `interrupted` (offered for
//! resume: `POST /api/campaigns/{id}/resume`), read or make the token file, bind `--listen`,
//! print `listening on http://ADDR:PORT` (the one line on standard output), serve. On SIGTERM
//! or SIGINT, the one shutdown path of every rig-driving process ([`crate::shutdown`]): the
//! motor first (the listener halts every motor of the process), then the runner stores its run
//! `interrupted` and pauses the campaign, the live streams are ended, and the process exits 0
//! within [`EXIT_WITHIN`].

use std::future::IntoFuture;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::serve::ListenerExt;
use rig_web::{LiveHub, WebConfig};

use super::live::Live;
use super::rig::RigSpec;
use super::state::lock;
use super::{token, Service};
use crate::shutdown::{Shutdown, Signal};
use crate::store::{CampaignStatus, Store};

/// How long after a shutdown signal the process is gone at the latest (what a service manager
/// expects of an orderly stop: systemd's `TimeoutStopSec=5`).
pub const EXIT_WITHIN: Duration = Duration::from_millis(4500);

/// How long the runner gets to store its run after a shutdown signal.
const RUNNER_GRACE: Duration = Duration::from_secs(3);

/// The kernel send buffer of every connection, bytes (the kernel doubles it for its own
/// bookkeeping). Fixed, not autotuned up to megabytes: a live client that stops reading fills
/// it within seconds, and then its own queue, so it is noticed and dropped (told so) rather
/// than left holding megabytes of kernel memory.
const SEND_BUFFER_BYTES: usize = 32 * 1024;

/// What `rigd serve` was asked for.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// The rig.
    pub rig: RigSpec,
    /// The database.
    pub db: PathBuf,
    /// Where to listen (port 0: any free port).
    pub listen: SocketAddr,
    /// The token file (default: `<db stem>.token` beside the database).
    pub token_file: Option<PathBuf>,
    /// Reads need the token on loopback too.
    pub read_token: bool,
}

/// Serve until a shutdown signal. Errors are one line for the user.
pub fn run(cfg: ServeConfig) -> Result<(), String> {
    // Before anything can move the motor.
    let shutdown =
        Shutdown::listen().map_err(|e| format!("cannot listen for SIGINT and SIGTERM: {e}"))?;
    let mut store = Store::open(&cfg.db).map_err(|e| e.to_string())?;
    offer_dead_campaigns(&mut store);
    drop(store);
    let token_path = cfg
        .token_file
        .clone()
        .unwrap_or_else(|| token::default_path(&cfg.db));
    let (token, created) = token::load_or_create(&token_path)?;
    tracing::info!(
        token_file = %token_path.display(),
        token_id = token.id(),
        "API token {}",
        if created { "made" } else { "read" }
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("rigd-web")
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    let result = rt.block_on(serve(cfg, token, shutdown));
    rt.shutdown_timeout(Duration::from_millis(200));
    result
}

/// Campaigns left `running` by a process that is gone: claimed (which marks their running
/// run `interrupted`, to be repeated) and set `interrupted`, so that the dashboard offers them
/// for resume. One another live process runs is left alone.
fn offer_dead_campaigns(store: &mut Store) {
    let running: Vec<i64> = match store.campaigns() {
        Ok(all) => all
            .into_iter()
            .filter(|c| c.status == CampaignStatus::Running)
            .map(|c| c.id)
            .collect(),
        Err(e) => {
            tracing::warn!(error = %e, "cannot list the campaigns");
            return;
        }
    };
    for id in running {
        match store.claim(id) {
            Ok(runs) => {
                let note = "left running by a process that is gone: resume it";
                match store.set_status(id, CampaignStatus::Interrupted, Some(note)) {
                    Ok(()) => tracing::warn!(
                        campaign_id = id,
                        interrupted_runs = runs,
                        "campaign {id} was left running by a process that is gone: offered for resume (POST /api/campaigns/{id}/resume)"
                    ),
                    Err(e) => tracing::warn!(campaign_id = id, error = %e, "cannot mark campaign {id} interrupted"),
                }
            }
            Err(e) => {
                tracing::info!(campaign_id = id, reason = %e, "campaign {id} is left to its runner")
            }
        }
    }
}

async fn serve(
    cfg: ServeConfig,
    token: rig_web::ApiToken,
    shutdown: Shutdown,
) -> Result<(), String> {
    let listener = tokio::net::TcpListener::bind(cfg.listen)
        .await
        .map_err(|e| format!("--listen {}: {e}", cfg.listen))?;
    let addr = listener
        .local_addr()
        .map_err(|e| format!("--listen {}: {e}", cfg.listen))?;
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = rustix::net::sockopt::set_socket_send_buffer_size(&*tcp, SEND_BUFFER_BYTES)
        {
            tracing::debug!(error = %e, "cannot set a connection's send buffer");
        }
    });
    let live = Live::new(LiveHub::default());
    let publisher = live
        .spawn_publisher()
        .map_err(|e| format!("cannot start the live publisher: {e}"))?;
    let replay = match &cfg.rig.choice {
        crate::rig::RigChoice::Replay(path) => Some(super::replay::start(
            path,
            cfg.rig.speed,
            Arc::clone(&live),
        )?),
        _ => None,
    };
    let service = Arc::new(Service::new(
        cfg.rig,
        cfg.db,
        Arc::clone(&live),
        shutdown.clone(),
    )?);
    let web = WebConfig::new(token, addr).read_token(cfg.read_token);
    let app = rig_web::router(Arc::clone(&service), web);
    println!("listening on http://{addr}");
    tracing::info!(%addr, rig = %service.rig.describe(), db = %service.db_path.display(), "serving");

    let (signalled_tx, mut signalled_rx) = tokio::sync::watch::channel(false);
    let stopping = Arc::clone(&service);
    let graceful = async move {
        let signal = shutdown.wait().await;
        let _ = signalled_tx.send(true);
        stopping.shut_down(signal).await;
    };
    let server = axum::serve(
        listener,
        app.into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(graceful)
    .into_future();
    let deadline = async move {
        let _ = signalled_rx.wait_for(|s| *s).await;
        tokio::time::sleep(EXIT_WITHIN).await;
    };
    let result = tokio::select! {
        r = server => r.map_err(|e| format!("serving on {addr}: {e}")),
        () = deadline => {
            tracing::warn!("connections still open at the shutdown deadline: closed");
            Ok(())
        }
    };
    live.close();
    let _ = publisher.join();
    if let Some(player) = replay {
        let _ = player.join();
    }
    tracing::info!("rigd serve stopped");
    result
}

impl Service {
    /// The shutdown: the job's motor first, then its runner (which sees the signal) stores the
    /// run `interrupted` and pauses the campaign (waited for up to [`RUNNER_GRACE`]), then the
    /// live streams end.
    async fn shut_down(&self, signal: Signal) {
        let ended = {
            let slot = lock(&self.slot);
            slot.as_ref().map(|job| {
                // The signal listener halted the motor already; once more, and held.
                if let Some(m) = &job.motor {
                    m.stop_and_hold();
                }
                job.ended.clone()
            })
        };
        tracing::warn!(signal = signal.name(), "shutting down: motor stopped");
        if let Some(mut ended) = ended {
            match tokio::time::timeout(RUNNER_GRACE, ended.wait_for(Option::is_some)).await {
                Ok(_) => tracing::info!("the runner stored its run"),
                Err(_) => tracing::error!(
                    "the runner did not finish within {} s (the motor is stopped; resume repeats the run)",
                    RUNNER_GRACE.as_secs()
                ),
            }
        }
        // The twins last: cancelled at their next sample, joined off the runtime.
        let twins = self.twins.cancel_all();
        if !twins.is_empty() {
            let joined = tokio::task::spawn_blocking(move || drop(twins));
            if tokio::time::timeout(TWIN_GRACE, joined).await.is_err() {
                tracing::warn!("twin runs still stopping at the shutdown deadline");
            } else {
                tracing::info!("twin runs cancelled");
            }
        }
        self.live.close();
    }
}

/// How long the shutdown waits for cancelled twin runs to stop.
const TWIN_GRACE: Duration = Duration::from_secs(2);
