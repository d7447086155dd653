//! Typed publishers and subscribers over a Zenoh session.

use std::marker::PhantomData;
use std::sync::Arc;
use std::time::Instant;

use ugrasp_msgs::{decode, encode, Message};
use zenoh::bytes::Encoding;
use zenoh::handlers::{FifoChannel, FifoChannelHandler, RingChannel, RingChannelHandler};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use crate::error::{zenoh_err, Error, Result};
use crate::stats::NodeStats;
use crate::topic::{Delivery, Namespace, Topic};

/// The Zenoh encoding of a message type: CDR with the ROS 2 type name as schema.
pub fn encoding_of<M: Message>() -> Encoding {
    Encoding::APPLICATION_CDR.with_schema(M::DEFINITION.name)
}

/// The ROS 2 type name carried by a sample's encoding, if it is CDR with a schema.
pub fn type_name_of(encoding: &Encoding) -> Option<String> {
    let text = encoding.to_string();
    let (mime, schema) = text.split_once(';')?;
    (mime == "application/cdr" && !schema.is_empty()).then(|| schema.to_owned())
}

/// A session, the namespace it works in, and the counters its traffic feeds.
#[derive(Clone, Debug)]
pub struct Bus {
    session: zenoh::Session,
    namespace: Namespace,
    stats: Arc<NodeStats>,
}

/// How a subscriber buffers samples it has not read yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Buffering {
    /// Keep only the newest sample (frames: never work on a stale one).
    Latest,
    /// Keep up to this many in arrival order. A full queue holds up delivery on the whole
    /// session (Zenoh's FIFO handler waits for room), so read every queued subscriber often.
    Queue(usize),
}

impl Bus {
    /// A bus over an open session.
    pub fn new(session: zenoh::Session, namespace: Namespace) -> Self {
        Self { session, namespace, stats: Arc::default() }
    }

    /// The session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The namespace.
    pub fn namespace(&self) -> &Namespace {
        &self.namespace
    }

    /// The traffic counters.
    pub fn stats(&self) -> &Arc<NodeStats> {
        &self.stats
    }

    /// Declares a publisher on a topic of the namespace.
    pub async fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Publisher<M>> {
        self.publisher_at(self.namespace.topic_key(&topic), topic.delivery).await
    }

    /// Declares a publisher on any key.
    pub async fn publisher_at<M: Message>(&self, key: String, delivery: Delivery) -> Result<Publisher<M>> {
        let congestion = match delivery {
            Delivery::Block => CongestionControl::Block,
            Delivery::Drop => CongestionControl::Drop,
        };
        let inner = self
            .session
            .declare_publisher(key.clone())
            .encoding(encoding_of::<M>())
            .congestion_control(congestion)
            .await
            .map_err(zenoh_err("declaring publisher", &key))?;
        Ok(Publisher { inner, key, stats: self.stats.clone(), _msg: PhantomData })
    }

    /// True when something subscribes to `path` under the namespace (Zenoh's matching status).
    pub async fn has_subscribers_on(&self, path: &str) -> Result<bool> {
        let key = format!("{}/{path}", self.namespace.as_str());
        let publisher =
            self.session.declare_publisher(key.clone()).await.map_err(zenoh_err("declaring publisher", &key))?;
        let matching = publisher.matching_status().await.map(|s| s.matching()).unwrap_or(false);
        let _ = publisher.undeclare().await;
        Ok(matching)
    }

    /// Declares a subscriber on a topic of the namespace.
    pub async fn subscriber<M: Message>(&self, topic: Topic<M>, buffering: Buffering) -> Result<Subscriber<M>> {
        self.subscriber_at(self.namespace.topic_key(&topic), buffering).await
    }

    /// Declares a subscriber on any key expression.
    pub async fn subscriber_at<M: Message>(&self, key: String, buffering: Buffering) -> Result<Subscriber<M>> {
        let declare = self.session.declare_subscriber(key.clone());
        let err = zenoh_err("declaring subscriber", &key);
        let inner = match buffering {
            Buffering::Latest => declare.with(RingChannel::new(1)).await.map(Handler::Ring),
            Buffering::Queue(n) => declare.with(FifoChannel::new(n.max(1))).await.map(Handler::Fifo),
        }
        .map_err(err)?;
        Ok(Subscriber { inner, key, stats: self.stats.clone(), _msg: PhantomData })
    }
}

/// A publisher of one message type on one key.
#[derive(Debug)]
pub struct Publisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
    stats: Arc<NodeStats>,
    _msg: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    /// Encodes and publishes a message.
    pub async fn put(&self, msg: &M) -> Result<()> {
        let bytes = encode(msg).map_err(|source| Error::Encode { key: self.key.clone(), source })?;
        self.inner.put(bytes).await.map_err(zenoh_err("publishing", &self.key))?;
        self.stats.count_published();
        Ok(())
    }

    /// The key it publishes on.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// True if at least one subscriber matches this publisher now.
    pub async fn has_subscribers(&self) -> bool {
        self.inner.matching_status().await.map(|s| s.matching()).unwrap_or(false)
    }
}

#[derive(Debug)]
enum Handler {
    Ring(zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>),
    Fifo(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
}

impl Handler {
    async fn recv(&self) -> Option<Sample> {
        match self {
            Handler::Ring(s) => s.handler().recv_async().await.ok(),
            Handler::Fifo(s) => s.handler().recv_async().await.ok(),
        }
    }
}

/// A message as it arrived: the decoded value, the key it came on, when it came.
#[derive(Debug, Clone)]
pub struct Received<M> {
    /// The decoded message.
    pub msg: M,
    /// The key it was published on.
    pub key: String,
    /// When the sample reached this process.
    pub arrived: Instant,
}

/// A subscriber that yields decoded messages and counts (and logs) payloads that do not decode.
#[derive(Debug)]
pub struct Subscriber<M> {
    inner: Handler,
    key: String,
    stats: Arc<NodeStats>,
    _msg: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    /// The next message that decodes; `None` once the session is closed.
    ///
    /// A payload that does not decode is logged with its key and the reason, counted in the
    /// node's status, and skipped: bad input never ends the subscription.
    pub async fn recv(&self) -> Option<Received<M>> {
        loop {
            let sample = self.inner.recv().await?;
            let arrived = Instant::now();
            if sample.kind() == SampleKind::Delete {
                continue;
            }
            let key = sample.key_expr().as_str().to_owned();
            let bytes = sample.payload().to_bytes();
            match decode::<M>(&bytes) {
                Ok(msg) => {
                    self.stats.count_received();
                    return Some(Received { msg, key, arrived });
                }
                Err(e) => {
                    let reason =
                        format!("'{key}': payload of {} bytes is not a {}: {e}", bytes.len(), M::DEFINITION.name);
                    self.stats.count_decode_error(&key, reason);
                }
            }
        }
    }

    /// The key expression subscribed to.
    pub fn key(&self) -> &str {
        &self.key
    }
}
