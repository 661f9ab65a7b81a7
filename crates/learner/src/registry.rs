//! The registered workers: who may stream, as which id, from where, and for how long.
//!
//! A slot is held by activity, not by a connection: an entry is forgotten once no transitions came
//! from it (and it did not register again) for the idle time, whatever streams it holds open, so 256
//! registrations that each keep one stream open after one empty batch can no longer hold the door shut
//! for ever. A worker that reconnects proves its old registration and keeps its slot; one that stops
//! deregisters; one peer address may hold only its share of the slots; and a registration has at most
//! one transition stream, a newer one ending the older. At a cap, a registration whose stream has
//! closed (a worker that crashed without deregistering, or stopped) is evicted before a newcomer is
//! refused, so that a crash-looping worker cannot use up its host's slots.

use std::collections::BTreeMap;
use std::net::IpAddr;

use crate::accounting::OpenEpisode;
use rewardmux_service::ServiceError;
use rewardmux_service::auth::secrets_equal;
use tokio_util::sync::CancellationToken;

/// One registered worker as the status shows it.
#[derive(Debug, Clone, Default)]
pub struct WorkerEntry {
    /// Name it registered with.
    pub name: String,
    /// Environment copies it steps.
    pub num_envs: u32,
    /// When it last registered or sent transitions: its idle time counts from here.
    pub last_seen_unix_ms: u64,
    /// Transitions admitted from it.
    pub env_steps: u64,
    /// Weights versions its oldest transition of the latest batch is behind the newest.
    pub policy_lag: u64,
    /// Registrations of this slot, the first included.
    pub sessions: u32,
    /// Its streams' proof of identity, handed out at registration (never shown).
    secret: String,
    /// The address it registered from, for the per-peer cap.
    peer: Option<IpAddr>,
    /// Its open transition stream: a number of its own and the token that ends it.
    stream: Option<(u64, CancellationToken)>,
    /// Whether its last stream closed and none has opened since (it may be evicted at a cap).
    stream_closed: bool,
    /// Each copy's episode in progress, as the learner counts it.
    episodes: Vec<OpenEpisode>,
}

impl WorkerEntry {
    /// Whether a transition stream of it is open now.
    pub fn connected(&self) -> bool {
        self.stream.is_some()
    }

    fn end_stream(&mut self) {
        if let Some((_, token)) = self.stream.take() {
            token.cancel();
        }
    }
}

/// The registered workers, by id.
#[derive(Debug)]
pub struct WorkerRegistry {
    workers: BTreeMap<u32, WorkerEntry>,
    /// Most workers held at once.
    pub max_workers: usize,
    /// Most workers held at once that registered from one address.
    pub max_per_peer: usize,
    /// How long an entry is kept after it last registered or sent transitions.
    pub idle_ms: u64,
    streams_opened: u64,
    /// Changes a client could see at once: registrations, streams opened and closed, entries removed.
    changes: u64,
    /// Registrations evicted at a cap since the learner started.
    evicted: u64,
}

impl Default for WorkerRegistry {
    fn default() -> Self {
        Self::new(256, 64, 120_000)
    }
}

impl WorkerRegistry {
    /// An empty registry holding at most `max_workers`, `max_per_peer` of them from one address, and
    /// forgetting those inactive for `idle_ms`.
    pub fn new(max_workers: usize, max_per_peer: usize, idle_ms: u64) -> Self {
        Self { workers: BTreeMap::new(), max_workers, max_per_peer, idle_ms, streams_opened: 0, changes: 0, evicted: 0 }
    }

    /// Adds worker `id` (seen now, not connected until a stream opens) with its stream secret, after
    /// forgetting idle entries; refuses past `max_workers`, or past `max_per_peer` from `peer`.
    pub fn register(
        &mut self,
        id: u32,
        name: String,
        num_envs: u32,
        secret: String,
        peer: Option<IpAddr>,
        now_ms: u64,
    ) -> Result<(), ServiceError> {
        self.forget_idle(now_ms);
        if self.workers.len() >= self.max_workers && !self.evict_closed(|_| true) {
            return Err(ServiceError::TooManyWorkers(self.max_workers));
        }
        if let Some(ip) = peer
            && self.workers.values().filter(|w| w.peer == Some(ip)).count() >= self.max_per_peer
            && !self.evict_closed(|w| w.peer == Some(ip))
        {
            return Err(ServiceError::TooManyFromPeer(ip.to_string(), self.max_per_peer));
        }
        let episodes = vec![OpenEpisode::default(); num_envs as usize];
        let entry = WorkerEntry {
            name,
            num_envs,
            last_seen_unix_ms: now_ms,
            secret,
            peer,
            episodes,
            sessions: 1,
            ..Default::default()
        };
        self.workers.insert(id, entry);
        self.changes += 1;
        Ok(())
    }

    /// Worker `id` came back with its registration's `secret`: it keeps its slot (and its counts) with
    /// `name` and `num_envs` as it says now, its stream ended and its episodes in progress dropped (it
    /// starts its environments over); returns its new session count, or `None` when `id` is not
    /// registered or `secret` is not its (a new registration is due then).
    pub fn register_again(
        &mut self,
        id: u32,
        secret: Option<&str>,
        name: String,
        num_envs: u32,
        peer: Option<IpAddr>,
        now_ms: u64,
    ) -> Option<u32> {
        self.forget_idle(now_ms);
        self.verify(id, secret).ok()?;
        let entry = self.workers.get_mut(&id)?;
        entry.end_stream();
        entry.stream_closed = false;
        entry.name = name;
        entry.num_envs = num_envs;
        entry.peer = peer;
        entry.episodes = vec![OpenEpisode::default(); num_envs as usize];
        entry.last_seen_unix_ms = now_ms;
        entry.sessions += 1;
        let session = entry.sessions;
        self.changes += 1;
        Some(session)
    }

    /// Evicts the least recently seen entry among those `among` picks whose stream has closed;
    /// whether there was one.
    fn evict_closed(&mut self, among: impl Fn(&WorkerEntry) -> bool) -> bool {
        let oldest =
            self.workers.iter().filter(|(_, w)| w.stream_closed && among(w)).min_by_key(|(_, w)| w.last_seen_unix_ms);
        let Some((&id, _)) = oldest else { return false };
        self.workers.remove(&id);
        (self.evicted, self.changes) = (self.evicted + 1, self.changes + 1);
        true
    }

    /// Registrations evicted at a cap since the learner started.
    pub fn evicted(&self) -> u64 {
        self.evicted
    }

    /// Worker `id` (proven by `secret`) gives its slot back; its stream ends.
    pub fn deregister(&mut self, id: u32, secret: Option<&str>) -> Result<(), ServiceError> {
        self.verify(id, secret)?;
        if let Some(mut entry) = self.workers.remove(&id) {
            entry.end_stream();
        }
        self.changes += 1;
        Ok(())
    }

    /// Forgets, and ends the streams of, entries that neither registered nor sent transitions for more
    /// than `idle_ms`.
    pub fn forget_idle(&mut self, now_ms: u64) {
        let (idle_ms, before) = (self.idle_ms, self.workers.len());
        self.workers.retain(|_, w| {
            let keep = now_ms.saturating_sub(w.last_seen_unix_ms) <= idle_ms;
            if !keep {
                w.end_stream();
            }
            keep
        });
        self.changes += (before - self.workers.len()) as u64;
    }

    /// A count that moves whenever an entry is added, removed, or its stream opens or closes: a cached
    /// status older than the last change is stale.
    pub fn changes(&self) -> u64 {
        self.changes
    }

    /// Whether `id` is registered and `secret` is its registration's.
    pub fn verify(&self, id: u32, secret: Option<&str>) -> Result<(), ServiceError> {
        let entry = self.workers.get(&id).ok_or(ServiceError::UnknownWorker(id))?;
        match secret {
            Some(s) if secrets_equal(s, &entry.secret) => Ok(()),
            _ => Err(ServiceError::NotThisWorker(id)),
        }
    }

    /// The episodes in progress of `id`'s copies.
    pub fn episodes_mut(&mut self, id: u32) -> Option<&mut [OpenEpisode]> {
        self.workers.get_mut(&id).map(|w| w.episodes.as_mut_slice())
    }

    /// Notes an admitted batch of `transitions` whose oldest policy version is `oldest` when the newest
    /// published one is `newest`; only transitions count as activity (an empty batch keeps no slot).
    pub fn saw_batch(&mut self, id: u32, transitions: usize, oldest: u64, newest: u64, now_ms: u64) {
        if let Some(w) = self.workers.get_mut(&id) {
            if transitions > 0 {
                w.last_seen_unix_ms = now_ms;
            }
            w.policy_lag = newest.saturating_sub(oldest);
        }
    }

    /// Counts `transitions` of `id` inserted into replay (with the run's own count, under one lock, so
    /// a status never shows the two apart).
    pub fn inserted(&mut self, id: u32, transitions: u64) {
        if let Some(w) = self.workers.get_mut(&id) {
            w.env_steps += transitions;
        }
    }

    /// A transition stream of `id` opened: the one it had before is ended. Returns the stream's number
    /// (for [`Self::stream_closed`]) and the token that fires when it must end.
    pub fn stream_opened(&mut self, id: u32) -> Option<(u64, CancellationToken)> {
        let w = self.workers.get_mut(&id)?;
        w.end_stream();
        self.streams_opened += 1;
        let token = CancellationToken::new();
        w.stream = Some((self.streams_opened, token.clone()));
        w.stream_closed = false;
        self.changes += 1;
        Some((self.streams_opened, token))
    }

    /// Transition stream `number` of `id` closed (a replaced one changes nothing).
    pub fn stream_closed(&mut self, id: u32, number: u64) {
        if let Some(w) = self.workers.get_mut(&id)
            && w.stream.as_ref().is_some_and(|(n, _)| *n == number)
        {
            w.stream = None;
            w.stream_closed = true;
            self.changes += 1;
        }
    }

    /// Every worker, by id.
    pub fn iter(&self) -> impl Iterator<Item = (&u32, &WorkerEntry)> {
        self.workers.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOCAL: Option<IpAddr> = Some(IpAddr::V4(std::net::Ipv4Addr::LOCALHOST));

    fn registry_of(max_workers: usize, max_per_peer: usize, idle_ms: u64) -> WorkerRegistry {
        WorkerRegistry::new(max_workers, max_per_peer, idle_ms)
    }

    #[test]
    fn at_a_cap_a_registration_whose_stream_closed_is_evicted_and_one_still_streaming_is_not() {
        let mut registry = registry_of(3, 2, 120_000);
        let other = Some(IpAddr::V4(std::net::Ipv4Addr::new(127, 0, 0, 2)));
        // A crash loop from one address: each registration streams, then its stream closes.
        for id in 0..300 {
            registry.register(id, "crashing".into(), 1, format!("s{id}"), LOCAL, u64::from(id)).unwrap();
            let (number, _) = registry.stream_opened(id).unwrap();
            registry.stream_closed(id, number);
        }
        assert_eq!((registry.iter().count(), registry.evicted()), (2, 298), "its share, the oldest evicted");
        registry.register(500, "honest".into(), 1, "h".into(), other, 400).unwrap();
        registry.stream_opened(500).unwrap();
        // Registered and streaming, or registered and not yet streaming: neither is evicted.
        registry.register(501, "fresh".into(), 1, "f".into(), LOCAL, 401).unwrap();
        assert!(registry.verify(500, Some("h")).is_ok() && registry.verify(501, Some("f")).is_ok());
        registry.register(502, "also".into(), 1, "a".into(), LOCAL, 402).unwrap();
        let refused = registry.register(503, "more".into(), 1, "m".into(), other, 403);
        assert!(matches!(refused, Err(ServiceError::TooManyWorkers(3))), "nothing closed is left: {refused:?}");
        assert!(registry.register_again(500, Some("h"), "honest".into(), 1, other, 404).is_some(), "it keeps its slot");
    }

    #[test]
    fn the_registry_counts_batches_and_lag_per_worker() {
        let mut registry = WorkerRegistry::default();
        registry.register(1, "a".into(), 4, "s1".into(), LOCAL, 10).unwrap();
        registry.register(2, "b".into(), 2, "s2".into(), LOCAL, 11).unwrap();
        registry.stream_opened(1);
        registry.saw_batch(1, 256, 3, 7, 20);
        registry.inserted(1, 256);
        registry.saw_batch(1, 100, 7, 7, 30);
        registry.inserted(1, 100);
        registry.saw_batch(9, 5, 0, 7, 40);
        registry.inserted(9, 5);
        let entries: Vec<(u32, WorkerEntry)> = registry.iter().map(|(&id, w)| (id, w.clone())).collect();
        assert_eq!(entries.len(), 2, "an unknown id changes nothing");
        let (a, b) = (&entries[0].1, &entries[1].1);
        assert_eq!((a.connected(), a.last_seen_unix_ms, a.env_steps, a.policy_lag), (true, 30, 356, 0));
        assert_eq!((b.connected(), b.env_steps), (false, 0), "connected only while a stream is open");
        registry.saw_batch(2, 1, 2, 7, 50);
        assert_eq!(registry.iter().nth(1).unwrap().1.policy_lag, 5);
        registry.saw_batch(2, 0, 7, 7, 90);
        assert_eq!(registry.iter().nth(1).unwrap().1.last_seen_unix_ms, 50, "an empty batch is no activity");
    }

    #[test]
    fn a_worker_is_who_it_registered_as() {
        let mut registry = WorkerRegistry::default();
        registry.register(1, "a".into(), 1, "secret-a".into(), LOCAL, 0).unwrap();
        registry.register(2, "b".into(), 1, "secret-b".into(), LOCAL, 0).unwrap();
        assert!(registry.verify(1, Some("secret-a")).is_ok());
        for (id, secret) in [(1, Some("secret-b")), (1, None), (2, Some("secret-a"))] {
            assert!(matches!(registry.verify(id, secret), Err(ServiceError::NotThisWorker(_))), "{id} {secret:?}");
            assert!(registry.deregister(id, secret).is_err(), "no one else gives a slot back");
            assert_eq!(registry.register_again(id, secret, "x".into(), 1, LOCAL, 0), None);
        }
        assert!(matches!(registry.verify(3, Some("secret-a")), Err(ServiceError::UnknownWorker(3))));
        registry.deregister(1, Some("secret-a")).unwrap();
        assert_eq!(registry.iter().map(|(&id, _)| id).collect::<Vec<_>>(), vec![2]);
    }

    #[test]
    fn an_open_stream_holds_no_slot_past_the_idle_time() {
        let mut registry = registry_of(2, 2, 1000);
        registry.register(1, "streaming".into(), 1, "s".into(), LOCAL, 0).unwrap();
        let (_, token) = registry.stream_opened(1).unwrap();
        registry.register(2, "sending".into(), 1, "s".into(), LOCAL, 0).unwrap();
        let refused = registry.register(3, "third".into(), 1, "s".into(), LOCAL, 500).unwrap_err();
        assert!(refused.to_string().contains("already holds 2 registered workers"), "{refused}");
        registry.saw_batch(2, 32, 0, 0, 900);
        // Past the idle time the worker that only held its stream open is forgotten, its stream ended.
        registry.register(3, "third".into(), 1, "s".into(), LOCAL, 1500).unwrap();
        let ids: Vec<u32> = registry.iter().map(|(&id, _)| id).collect();
        assert_eq!(ids, vec![2, 3]);
        assert!(token.is_cancelled());
    }

    #[test]
    fn one_peer_holds_only_its_share() {
        let mut registry = registry_of(10, 2, 1000);
        let other = Some(IpAddr::V4(std::net::Ipv4Addr::new(10, 0, 0, 7)));
        registry.register(1, "a".into(), 1, "s".into(), LOCAL, 0).unwrap();
        registry.register(2, "b".into(), 1, "s".into(), LOCAL, 0).unwrap();
        let refused = registry.register(3, "c".into(), 1, "s".into(), LOCAL, 0).unwrap_err();
        assert!(refused.to_string().contains("127.0.0.1 already holds 2"), "{refused}");
        registry.register(3, "c".into(), 1, "s".into(), other, 0).unwrap();
    }

    #[test]
    fn a_worker_that_comes_back_keeps_its_slot_and_one_stream() {
        let mut registry = registry_of(1, 1, 1000);
        registry.register(1, "a".into(), 2, "s".into(), LOCAL, 0).unwrap();
        let (first, old) = registry.stream_opened(1).unwrap();
        registry.inserted(1, 40);
        // A second stream replaces the first: the old one is told to end, its close changes nothing.
        let (second, new) = registry.stream_opened(1).unwrap();
        assert!(old.is_cancelled() && !new.is_cancelled());
        registry.stream_closed(1, first);
        assert!(registry.iter().next().unwrap().1.connected());
        assert_eq!(registry.register_again(1, Some("s"), "a2".into(), 3, LOCAL, 700), Some(2));
        let entry = registry.iter().next().unwrap().1.clone();
        assert!(new.is_cancelled() && !entry.connected(), "its old stream ends");
        assert_eq!((entry.name.as_str(), entry.num_envs, entry.env_steps, entry.last_seen_unix_ms), ("a2", 3, 40, 700));
        assert_eq!(registry.episodes_mut(1).unwrap(), &[OpenEpisode::default(); 3], "it starts its copies over");
        registry.stream_closed(1, second);
    }
}
