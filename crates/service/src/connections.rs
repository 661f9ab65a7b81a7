//! The connections a server admits: at most `max` at once and `max_per_peer` from one IP address (so
//! that one address cannot take every slot, idle or not), and each must send its first
//! [`PREFACE_BYTES`] bytes (the whole HTTP/2 client preface, or the start of a TLS ClientHello, whose
//! handshake has its own timeout) within [`PREFACE_TIMEOUT`]. A connection past the cap is
//! closed as it is accepted, so its client fails at once instead of waiting in the backlog. The two go
//! together: a cap alone would let idle TCP connections lock every honest client out, and without one
//! nothing bounds the connections (and their buffers) at all.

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

/// How long an accepted connection may take to send its first [`PREFACE_BYTES`] bytes.
pub const PREFACE_TIMEOUT: Duration = Duration::from_secs(10);
/// The length of HTTP/2's client preface (`PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n`): until it is in, the
/// server waits with no timeout of its own, so one byte and silence would hold a slot for good.
pub const PREFACE_BYTES: usize = 24;

/// An accepted connection holding one of the server's connection slots until it closes.
pub struct Admitted {
    stream: TcpStream,
    _slot: OwnedSemaphorePermit,
    _peer_slot: PeerSlot,
    /// Until the peer's first [`PREFACE_BYTES`] bytes arrive.
    silence: Option<Pin<Box<tokio::time::Sleep>>>,
    /// Bytes read so far, counted up to [`PREFACE_BYTES`].
    received: usize,
}

impl AsyncRead for Admitted {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let read = Pin::new(&mut this.stream).poll_read(cx, buf);
        if let Some(silence) = &mut this.silence {
            match &read {
                Poll::Ready(Ok(())) => {
                    this.received += buf.filled().len() - before;
                    if this.received >= PREFACE_BYTES {
                        this.silence = None;
                    }
                }
                // Polled with the read, the timer wakes this task when it expires.
                Poll::Pending if silence.as_mut().poll(cx).is_ready() => {
                    let message = format!("{} bytes in the {PREFACE_TIMEOUT:?} after connecting", this.received);
                    return Poll::Ready(Err(io::Error::new(io::ErrorKind::TimedOut, message)));
                }
                _ => {}
            }
        }
        read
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
/// them from one IP address), each with `TCP_NODELAY` set ([`crate::transport::nodelay_incoming`]'s).
pub fn admitted_incoming(
    listener: TcpListener,
    max: usize,
    max_per_peer: usize,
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
        Some(Ok(Admitted { stream, _slot: slot, _peer_slot: peer_slot, silence, received: 0 }))
    })
}
