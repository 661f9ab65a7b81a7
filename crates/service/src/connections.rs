//! The connections a server admits: at most `max` at once and `max_per_peer` from one IP address (so
//! that one address cannot take every slot, idle or not), and each must send its first
//! [`PREFACE_BYTES`] bytes (the whole HTTP/2 client preface, or the start of a TLS ClientHello, whose
//! handshake has its own timeout) within [`PREFACE_TIMEOUT`], then make an RPC that passes the token
//! check within [`FIRST_RPC_TIMEOUT`] of it ([`Vouched`], which the token check keeps: with a token set,
//! no valid token, no slot). A connection past the cap is closed as it is accepted, so its client fails
//! at once instead of waiting in the backlog. They go together: a cap alone would let idle connections (TCP, or HTTP/2 that
//! answers PINGs) lock every honest client out, and without one nothing bounds the connections (and
//! their buffers) at all.

use std::collections::HashMap;
use std::io;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tonic::transport::server::{Connected, TcpConnectInfo};

use crate::auth::{VouchSlot, Vouched};

/// How long an accepted connection may take to send its first [`PREFACE_BYTES`] bytes.
pub const PREFACE_TIMEOUT: Duration = Duration::from_secs(10);
/// The length of HTTP/2's client preface (`PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n`): until it is in, the
/// server waits with no timeout of its own, so one byte and silence would hold a slot for good.
pub const PREFACE_BYTES: usize = 24;
/// How long a connection may go after its preface without an RPC that passed the token check. An
/// honest client sends its first RPC at once (a channel connects when it has one to send).
pub const FIRST_RPC_TIMEOUT: Duration = Duration::from_secs(5);

/// An accepted connection holding one of the server's connection slots until it closes.
pub struct Admitted {
    stream: TcpStream,
    _slot: OwnedSemaphorePermit,
    _peer_slot: PeerSlot,
    /// Until the peer's first [`PREFACE_BYTES`] bytes arrive.
    silence: Option<Pin<Box<tokio::time::Sleep>>>,
    /// Bytes read so far, counted up to [`PREFACE_BYTES`].
    received: usize,
    /// Whether an RPC of this connection passed the token check (`None`: no such deadline here).
    vouch: Option<VouchSlot>,
    /// From the preface until an RPC is vouched for.
    unvouched: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl Admitted {
    /// The read's error when a deadline passed: the preface's, then the first RPC's.
    fn deadline_passed(&mut self, cx: &mut Context<'_>, read: &Poll<io::Result<()>>, got: usize) -> Option<io::Error> {
        if let Some(silence) = &mut self.silence {
            match read {
                Poll::Ready(Ok(())) => {
                    self.received += got;
                    if self.received >= PREFACE_BYTES {
                        self.silence = None;
                        let first_rpc = self.vouch.as_ref().map(|_| Box::pin(tokio::time::sleep(FIRST_RPC_TIMEOUT)));
                        self.unvouched = first_rpc;
                    }
                }
                // Polled with the read, the timer wakes this task when it expires.
                Poll::Pending if silence.as_mut().poll(cx).is_ready() => {
                    let message = format!("{} bytes in the {PREFACE_TIMEOUT:?} after connecting", self.received);
                    return Some(io::Error::new(io::ErrorKind::TimedOut, message));
                }
                _ => {}
            }
            return None;
        }
        let timer = self.unvouched.as_mut()?;
        if self.vouch.as_ref().is_some_and(VouchSlot::vouched) {
            self.unvouched = None;
        } else if read.is_pending() && timer.as_mut().poll(cx).is_ready() {
            let message = format!("no RPC that passed the token check in the {FIRST_RPC_TIMEOUT:?} after its preface");
            return Some(io::Error::new(io::ErrorKind::TimedOut, message));
        }
        None
    }
}

impl AsyncRead for Admitted {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let read = Pin::new(&mut this.stream).poll_read(cx, buf);
        let got = buf.filled().len() - before;
        match this.deadline_passed(cx, &read, got) {
            Some(error) => Poll::Ready(Err(error)),
            None => read,
        }
    }
}

impl AsyncWrite for Admitted {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_shutdown(cx)
    }
}

impl Connected for Admitted {
    type ConnectInfo = TcpConnectInfo;

    /// The TCP peer's address, which the per-address registration cap reads.
    fn connect_info(&self) -> TcpConnectInfo {
        self.stream.connect_info()
    }
}

/// Open connections by peer address.
type PeerCounts = Arc<Mutex<HashMap<IpAddr, usize>>>;

/// One of a peer address's connection slots, given back when its connection closes.
struct PeerSlot {
    counts: PeerCounts,
    ip: IpAddr,
}

impl PeerSlot {
    /// A slot of `ip`'s, unless it holds `max_per_peer` already.
    fn take(counts: &PeerCounts, ip: IpAddr, max_per_peer: usize) -> Option<Self> {
        let mut open = counts.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let held = open.entry(ip).or_insert(0);
        if *held >= max_per_peer {
            return None;
        }
        *held += 1;
        Some(Self { counts: Arc::clone(counts), ip })
    }
}

impl Drop for PeerSlot {
    fn drop(&mut self) {
        let mut open = self.counts.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(held) = open.get_mut(&self.ip) {
            *held -= 1;
            if *held == 0 {
                open.remove(&self.ip);
            }
        }
    }
}

/// The connections of `listener` the server admits (at most `max` open at once, `max_per_peer` of
/// them from one IP address; with `vouched`, each closed unless it makes an RPC that passes the token
/// check within [`FIRST_RPC_TIMEOUT`] of its preface), each with `TCP_NODELAY` set
/// ([`crate::transport::nodelay_incoming`]'s).
pub fn admitted_incoming(
    listener: TcpListener,
    max: usize,
    max_per_peer: usize,
    vouched: Option<Vouched>,
) -> impl tokio_stream::Stream<Item = io::Result<Admitted>> {
    use tokio_stream::StreamExt;
    let slots = Arc::new(Semaphore::new(max));
    let peers = PeerCounts::default();
    crate::transport::nodelay_incoming(listener).filter_map(move |accepted| {
        let stream = match accepted {
            Ok(stream) => stream,
            Err(e) => return Some(Err(e)),
        };
        let peer = stream.peer_addr().ok()?;
        // The peer's share first: a flood from one address must not take the global slots it is refused.
        let Some(peer_slot) = PeerSlot::take(&peers, peer.ip(), max_per_peer) else {
            tracing::warn!("closed a connection from {peer}: it holds {max_per_peer} (--max-connections-per-peer)");
            return None;
        };
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            tracing::warn!("closed a connection from {peer}: {max} connections are open (--max-connections)");
            return None;
        };
        let silence = Some(Box::pin(tokio::time::sleep(PREFACE_TIMEOUT)));
        let vouch = vouched.as_ref().map(|v| v.enter(peer));
        let (_slot, _peer_slot) = (slot, peer_slot);
        Some(Ok(Admitted { stream, _slot, _peer_slot, silence, received: 0, vouch, unvouched: None }))
    })
}
