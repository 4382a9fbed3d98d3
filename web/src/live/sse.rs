//! One live client: a forwarder task moves events from the hub's broadcast subscription into the
//! client's own bounded queue, which the HTTP response drains. The forwarder never waits on the
//! client: when the queue is full (the client stopped reading, or reads slower than events
//! come) it puts a last [`Lagged`] frame in the slot kept for it, drops the subscription and
//! ends, so the publisher's ring no longer holds anything for that client and the client, when
//! it reads again, learns how many events it missed and that the stream is over.

use std::sync::Arc;

use futures_util::Stream;
use tokio::sync::{broadcast, mpsc};

use super::{Lagged, LiveEvent};

/// What a client's stream carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    /// A published event.
    Event(Arc<LiveEvent>),
    /// The last frame of a client that fell behind.
    Lagged(Lagged),
}

impl Frame {
    /// The SSE event type.
    pub fn name(&self) -> &'static str {
        match self {
            Frame::Event(e) => e.name(),
            Frame::Lagged(_) => Lagged::NAME,
        }
    }

    /// The SSE data (JSON).
    pub fn data_json(&self) -> String {
        match self {
            Frame::Event(e) => e.data_json(),
            Frame::Lagged(l) => serde_json::to_string(l)
                .unwrap_or_else(|_| format!("{{\"t_s\":0,\"missed\":{}}}", l.missed)),
        }
    }
}

/// Start forwarding `subscription` to a new client with a queue of `buffer` frames (one of
/// them kept for the final [`Lagged`]); the returned stream ends when the forwarder has ended
/// and the queue is drained. Needs a Tokio runtime (it spawns the forwarder).
pub fn client_stream(
    subscription: broadcast::Receiver<Arc<LiveEvent>>,
    buffer: usize,
) -> impl Stream<Item = Frame> + Send + 'static {
    let (tx, rx) = mpsc::channel(buffer.max(2));
    tokio::spawn(forward(subscription, tx));
    futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|f| (f, rx)) })
}

async fn forward(mut rx: broadcast::Receiver<Arc<LiveEvent>>, tx: mpsc::Sender<Frame>) {
    let mut last_t_s = 0.0;
    loop {
        let received = tokio::select! {
            biased;
            _ = tx.closed() => return,
            r = rx.recv() => r,
        };
        match received {
            Ok(event) => {
                last_t_s = event.t_s();
                // Single producer: the capacity seen here can only grow before the send.
                if tx.capacity() <= 1 {
                    // This event, and those already in the ring for it, will never reach it.
                    let missed = 1 + rx.len() as u64;
                    drop(rx);
                    tracing::warn!(missed, "live client fell behind: dropped");
                    let _ = tx.try_send(Frame::Lagged(Lagged {
                        t_s: last_t_s,
                        missed,
                    }));
                    return;
                }
                if tx.try_send(Frame::Event(event)).is_err() {
                    return;
                }
            }
            Err(broadcast::error::RecvError::Lagged(missed)) => {
                drop(rx);
                tracing::warn!(
                    missed,
                    "live client's forwarder fell a ring behind: dropped"
                );
                let _ = tx.try_send(Frame::Lagged(Lagged {
                    t_s: last_t_s,
                    missed,
                }));
                return;
            }
            Err(broadcast::error::RecvError::Closed) => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::LiveFeed;
    use crate::live::{LiveHub, LiveRate};
    use futures_util::StreamExt;
    use std::time::Duration;

    fn rate(t_s: f64) -> LiveEvent {
        LiveEvent::Rate(LiveRate {
            t_s,
            rate_g_per_s: 2.0,
        })
    }

    /// Wait (bounded) until the hub has `n` subscribers.
    async fn subscribers(hub: &LiveHub, n: usize) -> bool {
        for _ in 0..500 {
            if hub.subscribers() == n {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        false
    }

    #[tokio::test]
    async fn a_reading_client_gets_every_event_in_order() {
        let hub = LiveHub::new(64);
        let mut stream = Box::pin(client_stream(hub.subscribe(), 32));
        for i in 0..200 {
            hub.publish(rate(i as f64));
            let got = tokio::time::timeout(Duration::from_secs(5), stream.next()).await;
            match got {
                Ok(Some(Frame::Event(e))) => assert_eq!(e.t_s(), i as f64),
                other => panic!("event {i}: {other:?}"),
            }
        }
    }

    #[tokio::test]
    async fn a_client_that_stops_reading_is_dropped_and_told_how_many_it_missed() {
        let hub = LiveHub::new(1024);
        let stream = client_stream(hub.subscribe(), 8);
        // Let the forwarder take the queue's 7 free slots, then overflow it.
        for i in 0..7 {
            hub.publish(rate(i as f64));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
        for i in 7..20 {
            hub.publish(rate(i as f64));
        }
        assert!(
            subscribers(&hub, 0).await,
            "the stalled client still subscribed"
        );
        // Publishing on goes nowhere and never waits.
        for i in 20..5000 {
            assert_eq!(hub.publish(rate(i as f64)), 0);
        }
        let frames: Vec<Frame> = tokio::time::timeout(Duration::from_secs(5), stream.collect())
            .await
            .unwrap_or_default();
        let ts: Vec<f64> = frames
            .iter()
            .filter_map(|f| match f {
                Frame::Event(e) => Some(e.t_s()),
                Frame::Lagged(_) => None,
            })
            .collect();
        assert_eq!(ts, (0..7).map(f64::from).collect::<Vec<_>>());
        // Event 7 found the queue full (one slot kept): 7..19 were never delivered. How many
        // of them were already in the ring when the forwarder saw 7 depends on scheduling;
        // all of 7..19 (13) at most, 7 alone at least.
        match frames.last() {
            Some(Frame::Lagged(l)) => {
                assert!((1..=13).contains(&l.missed), "{l:?}");
                assert_eq!(l.t_s, 7.0);
            }
            other => panic!("no lagged frame: {other:?}"),
        }
    }

    #[tokio::test]
    async fn a_vanished_client_releases_its_subscription() {
        let hub = LiveHub::new(64);
        let stream = client_stream(hub.subscribe(), 8);
        assert_eq!(hub.subscribers(), 1);
        drop(stream);
        hub.publish(rate(0.0));
        assert!(subscribers(&hub, 0).await);
    }
}
