//! [`LiveHub`]: where the publisher sends live events. A `tokio::sync::broadcast` channel: a send
//! never waits for anyone, and a subscriber that falls a whole ring behind misses the oldest.
//! [`LiveHub::close`] ends every subscription (and so every live response), for a graceful
//! shutdown.

use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::broadcast;

use super::LiveEvent;
use crate::backend::LiveFeed;

/// The live event hub. Clone it into every publisher; the router subscribes through
/// [`LiveFeed`].
#[derive(Debug, Clone)]
pub struct LiveHub {
    /// `None` once closed. The lock is held only to clone or send, never across an await.
    tx: Arc<Mutex<Option<broadcast::Sender<Arc<LiveEvent>>>>>,
}

impl LiveHub {
    /// A hub whose ring holds `capacity` events (at least 16): how far the slowest subscriber's
    /// forwarder may fall behind before it misses events. Each SSE client then has its own
    /// buffer ([`WebConfig::sse_client_buffer`](crate::WebConfig::sse_client_buffer)).
    pub fn new(capacity: usize) -> Self {
        let (tx, _) = broadcast::channel(capacity.max(16));
        Self {
            tx: Arc::new(Mutex::new(Some(tx))),
        }
    }

    fn sender(&self) -> Option<broadcast::Sender<Arc<LiveEvent>>> {
        self.tx
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Publish an event to every subscriber. Never waits for a subscriber and never fails:
    /// with none (or after [`close`](Self::close)) the event is dropped. Returns how many
    /// subscribers it went to.
    pub fn publish(&self, event: LiveEvent) -> usize {
        self.sender()
            .map(|tx| tx.send(Arc::new(event)).unwrap_or(0))
            .unwrap_or(0)
    }

    /// Subscribers now (one per connected live client, plus any other).
    pub fn subscribers(&self) -> usize {
        self.sender().map(|tx| tx.receiver_count()).unwrap_or(0)
    }

    /// End every subscription, for good, in every clone: each subscriber gets what is already
    /// in its ring, then the end, so each live response finishes (axum's graceful shutdown
    /// waits for open responses). Later subscriptions end at once; later publishes go nowhere.
    pub fn close(&self) {
        self.tx
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
    }
}

impl Default for LiveHub {
    /// A hub of 1024 events.
    fn default() -> Self {
        Self::new(1024)
    }
}

impl LiveFeed for LiveHub {
    fn subscribe(&self) -> broadcast::Receiver<Arc<LiveEvent>> {
        match self.sender() {
            Some(tx) => tx.subscribe(),
            // A receiver whose sender is gone: it reports the end at once.
            None => broadcast::channel(1).1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::LiveRate;

    fn rate(t_s: f64) -> LiveEvent {
        LiveEvent::Rate(LiveRate {
            t_s,
            rate_g_per_s: 1.0,
        })
    }

    #[test]
    fn publishing_with_nobody_listening_is_fine_and_counts_nobody() {
        let hub = LiveHub::new(16);
        assert_eq!(hub.publish(rate(0.0)), 0);
        let _rx = hub.subscribe();
        assert_eq!(hub.publish(rate(1.0)), 1);
        assert_eq!(hub.subscribers(), 1);
    }

    #[test]
    fn a_subscriber_that_never_reads_never_holds_up_the_publisher() {
        let hub = LiveHub::new(16);
        let mut stalled = hub.subscribe();
        for i in 0..10_000 {
            hub.publish(rate(i as f64));
        }
        // The stalled one lost all but the last ring of 16 and is told how many.
        match stalled.try_recv() {
            Err(broadcast::error::TryRecvError::Lagged(n)) => assert_eq!(n, 10_000 - 16),
            other => panic!("expected lag, got {other:?}"),
        }
        let next = stalled.try_recv().map(|e| e.t_s()).ok();
        assert_eq!(next, Some((10_000 - 16) as f64));
    }

    #[test]
    fn closing_ends_every_subscription_in_every_clone() {
        let hub = LiveHub::new(16);
        let publisher = hub.clone();
        let mut rx = hub.subscribe();
        publisher.publish(rate(1.0));
        hub.close();
        // What was sent is still delivered, then the end.
        assert_eq!(rx.try_recv().map(|e| e.t_s()).ok(), Some(1.0));
        assert_eq!(
            rx.try_recv().err(),
            Some(broadcast::error::TryRecvError::Closed)
        );
        assert_eq!(publisher.publish(rate(2.0)), 0);
        let mut late = publisher.subscribe();
        assert_eq!(
            late.try_recv().err(),
            Some(broadcast::error::TryRecvError::Closed)
        );
        assert_eq!(hub.subscribers(), 0);
    }
}
