//! The twins alongside the server's campaigns (`"twin": true`): the same
//! [`CampaignTwin`] `rigd campaign --twin` runs, on its own connections and low-priority
//! threads, started by the campaign's job once the campaign is stored. [`Twins`] holds each one
//! beyond its job: when the runner returns the job tells it the campaign has ended
//! ([`Twins::campaign_ended`]) and its last predictions finish in the background, filling the
//! report in (`GET /api/campaigns/{id}/twin`) as they are stored. A shutdown signal cancels
//! every twin ([`Twins::cancel_all`]; what a cancelled run had not stored is run again by a
//! resume); a resumed campaign's earlier twin is cancelled before its new one starts.

use std::sync::Mutex;

use crate::campaign::twin::{CampaignTwin, TwinStatus};

use super::state::lock;

/// The twins held, by campaign.
#[derive(Default)]
pub struct Twins {
    held: Mutex<Vec<(i64, CampaignTwin)>>,
}

impl std::fmt::Debug for Twins {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ids: Vec<i64> = lock(&self.held).iter().map(|(id, _)| *id).collect();
        f.debug_struct("Twins").field("campaigns", &ids).finish()
    }
}

impl Twins {
    /// Hold `twin`, campaign `id`'s. Twins that have finished are let go (their predictions are
    /// in the database); they are returned to be dropped off the lock (a drop joins threads).
    pub fn hold(&self, id: i64, twin: CampaignTwin) -> Vec<CampaignTwin> {
        let mut held = lock(&self.held);
        let (done, keep): (Vec<_>, Vec<_>) = held.drain(..).partition(|(_, t)| t.is_finished());
        *held = keep;
        held.push((id, twin));
        done.into_iter().map(|(_, t)| t).collect()
    }

    /// Let go of campaign `id`'s twin, if one is held: the caller drops it (which cancels what
    /// still runs and joins its threads; call it off the async runtime).
    pub fn take(&self, id: i64) -> Option<CampaignTwin> {
        let mut held = lock(&self.held);
        let i = held.iter().position(|(c, _)| *c == id)?;
        Some(held.remove(i).1)
    }

    /// Cancel campaign `id`'s twin, if one is held, without waiting: it is told at once and let
    /// go; a thread of its own joins its threads (a prediction stops at its next sample).
    pub fn cancel(&self, id: i64) {
        if let Some(t) = self.take(id) {
            t.cancel();
            let joined = std::thread::Builder::new()
                .name("rigd-twin-cancel".into())
                .spawn(move || drop(t));
            if let Err(e) = joined {
                tracing::warn!(campaign_id = id, error = %e, "cannot join the cancelled twin's threads");
            }
        }
    }

    /// Campaign `id`'s runner has returned: its twin runs what is still due, then stops.
    pub fn campaign_ended(&self, id: i64) {
        if let Some((_, t)) = lock(&self.held).iter().find(|(c, _)| *c == id) {
            t.campaign_ended();
        }
    }

    /// Where campaign `id`'s twin stands, if this server holds one.
    pub fn status(&self, id: i64) -> Option<TwinStatus> {
        lock(&self.held)
            .iter()
            .find(|(c, _)| *c == id)
            .map(|(_, t)| t.status())
    }

    /// Cancel every twin (the shutdown): each is told at once; the returned handles join their
    /// threads when dropped.
    pub fn cancel_all(&self) -> Vec<CampaignTwin> {
        let all: Vec<CampaignTwin> = lock(&self.held).drain(..).map(|(_, t)| t).collect();
        for t in &all {
            t.cancel();
        }
        all
    }
}
