//! Control requests to a running campaign: `rigd campaign pause|abort|confirm-load` write one,
//! the runner takes it (marks it handled) between runs or at the load prompt.

use super::{now_unix_s, unknown_word, FromRow, Store, StoreError};
use rusqlite::params;
use serde::Serialize;

/// A control request to a running campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ControlRequest {
    /// Pause after the current run.
    PauseAfterRun,
    /// Pause now: the current run is aborted and repeated on resume.
    PauseNow,
    /// Abort the campaign: the current run is aborted.
    Abort,
    /// The operator has loaded the hopper (answers the load prompt of the current run; taken
    /// only by [`Store::take_load_confirmation`], never by [`Store::take_request`]).
    ConfirmLoad,
}

impl ControlRequest {
    /// Every request, in the order of the schema's CHECK.
    const ALL: [ControlRequest; 4] = [
        Self::PauseAfterRun,
        Self::PauseNow,
        Self::Abort,
        Self::ConfirmLoad,
    ];

    /// Stored word.
    pub fn as_str(self) -> &'static str {
        match self {
            ControlRequest::PauseAfterRun => "pause-after-run",
            ControlRequest::PauseNow => "pause-now",
            ControlRequest::Abort => "abort",
            ControlRequest::ConfirmLoad => "confirm-load",
        }
    }

    /// The request a stored word names.
    fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.as_str() == s)
    }
}

/// One stored request.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StoredRequest {
    /// Id.
    id: i64,
    /// What is asked.
    request: ControlRequest,
    /// When it was made, Unix s.
    created_unix_s: f64,
    /// Taken by the runner (or discarded when a runner claimed the campaign)?
    handled: bool,
}

impl FromRow for StoredRequest {
    const FROM: &'static str = "control_requests q";
    const COLUMNS: &'static str = "q.id, q.request, q.created_unix_s, q.handled";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        let request: String = r.get(1)?;
        Ok(StoredRequest {
            id: r.get(0)?,
            request: ControlRequest::parse(&request)
                .ok_or_else(|| unknown_word(1, "control request", &request))?,
            created_unix_s: r.get(2)?,
            handled: r.get(3)?,
        })
    }
}

impl Store {
    /// Ask the runner of a campaign to pause or abort.
    pub fn request(&mut self, id: i64, request: ControlRequest) -> Result<(), StoreError> {
        self.campaign(id)?;
        self.write(|tx| {
            tx.execute(
                "INSERT INTO control_requests (campaign_id, request, created_unix_s)
                 VALUES (?1, ?2, ?3)",
                params![id, request.as_str(), now_unix_s()],
            )?;
            Ok(())
        })
    }

    /// The oldest unhandled pause or abort request of a campaign.
    fn oldest_request(&self, id: i64) -> Result<Option<StoredRequest>, StoreError> {
        self.row(
            "WHERE q.campaign_id = ?1 AND q.handled = 0 AND q.request != 'confirm-load'
             ORDER BY q.id LIMIT 1",
            [id],
        )
    }

    /// Take the oldest unhandled control request of a campaign (marks it handled).
    pub fn take_request(&mut self, id: i64) -> Result<Option<ControlRequest>, StoreError> {
        let Some(oldest) = self.oldest_request(id)? else {
            return Ok(None);
        };
        self.write(|tx| {
            tx.execute(
                "UPDATE control_requests SET handled = 1 WHERE id = ?1",
                [oldest.id],
            )?;
            Ok(())
        })?;
        Ok(Some(oldest.request))
    }

    /// The oldest unhandled pause or abort request of a campaign, left unhandled (the load
    /// prompt looks, and the runner takes it between runs).
    pub fn pending_request(&self, id: i64) -> Result<Option<ControlRequest>, StoreError> {
        Ok(self.oldest_request(id)?.map(|q| q.request))
    }

    /// Take the load confirmations of a campaign: marks every unhandled one handled and says
    /// whether one was made at or after `since_unix_s` (older ones, made before the prompt,
    /// are stale and discarded).
    pub fn take_load_confirmation(
        &mut self,
        id: i64,
        since_unix_s: f64,
    ) -> Result<bool, StoreError> {
        let unhandled: Vec<StoredRequest> = self.rows(
            "WHERE q.campaign_id = ?1 AND q.handled = 0 AND q.request = 'confirm-load'",
            [id],
        )?;
        let Some(newest) = unhandled.iter().map(|q| q.created_unix_s).reduce(f64::max) else {
            return Ok(false);
        };
        self.write(|tx| {
            tx.execute(
                "UPDATE control_requests SET handled = 1
                 WHERE campaign_id = ?1 AND handled = 0 AND request = 'confirm-load'",
                [id],
            )?;
            Ok(())
        })?;
        Ok(newest >= since_unix_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::test_support::{store, stored_campaign};

    /// Every request of campaign `id`, oldest first.
    fn all(store: &Store, id: i64) -> Vec<StoredRequest> {
        store
            .rows("WHERE q.campaign_id = ?1 ORDER BY q.id", [id])
            .unwrap()
    }

    #[test]
    fn every_request_round_trips() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let before = now_unix_s();
        for r in ControlRequest::ALL {
            store.request(id, r).unwrap();
        }
        let rows = all(&store, id);
        assert_eq!(
            rows.iter().map(|q| q.request).collect::<Vec<_>>(),
            ControlRequest::ALL
        );
        assert!(rows
            .iter()
            .all(|q| !q.handled && q.created_unix_s >= before && q.created_unix_s <= now_unix_s()));
        assert!(matches!(
            store.request(id + 1, ControlRequest::Abort),
            Err(StoreError::NoCampaign(_))
        ));
    }

    #[test]
    fn requests_are_taken_oldest_first_and_confirmations_apart() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        store.request(id, ControlRequest::ConfirmLoad).unwrap();
        store.request(id, ControlRequest::PauseAfterRun).unwrap();
        store.request(id, ControlRequest::Abort).unwrap();
        assert_eq!(
            store.pending_request(id).unwrap(),
            Some(ControlRequest::PauseAfterRun)
        );
        // Looking does not take.
        assert_eq!(
            store.pending_request(id).unwrap(),
            Some(ControlRequest::PauseAfterRun)
        );
        assert_eq!(
            store.take_request(id).unwrap(),
            Some(ControlRequest::PauseAfterRun)
        );
        assert_eq!(store.take_request(id).unwrap(), Some(ControlRequest::Abort));
        assert_eq!(store.take_request(id).unwrap(), None);
        // The confirmation is still there, for the load prompt only.
        assert!(store.take_load_confirmation(id, 0.0).unwrap());
        assert!(!store.take_load_confirmation(id, 0.0).unwrap());
        assert!(all(&store, id).iter().all(|q| q.handled));
    }

    #[test]
    fn a_confirmation_older_than_the_prompt_is_discarded() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        store.request(id, ControlRequest::ConfirmLoad).unwrap();
        let after = now_unix_s() + 1.0;
        assert!(!store.take_load_confirmation(id, after).unwrap());
        // Discarded, not kept for a later prompt.
        assert!(!store.take_load_confirmation(id, 0.0).unwrap());
    }

    #[test]
    fn a_claim_discards_the_requests_made_before_it() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        store.request(id, ControlRequest::PauseNow).unwrap();
        store.claim(id).unwrap();
        assert_eq!(store.take_request(id).unwrap(), None);
        assert!(all(&store, id).iter().all(|q| q.handled));
    }
}
