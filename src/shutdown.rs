//! The process-wide shutdown signal: SIGINT or SIGTERM. The station, the
//! dashboard, the simulated vehicles and the demo all stop on it, so one
//! Ctrl-C ends every task, Zenoh's included. The shell (`crate::shell`)
//! hands each command a [`Shutdown`] set by it.

/// Resolves when the process receives SIGINT (Ctrl-C) or SIGTERM.
pub async fn signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            // No handler could be installed: never resolve from this arm.
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

/// A command's stop request: set once by SIGINT/SIGTERM ([`Shutdown::on_signal`])
/// or by a test ([`Shutdown::manual`]). Clones see the same request.
#[derive(Debug, Clone)]
pub struct Shutdown {
    rx: tokio::sync::watch::Receiver<bool>,
}

impl Shutdown {
    /// Set when the process receives SIGINT or SIGTERM ([`signal`]). Call
    /// inside the runtime: it spawns the task that waits for the signal.
    pub fn on_signal() -> Self {
        let (tx, shutdown) = Self::manual();
        tokio::spawn(async move {
            signal().await;
            let _ = tx.send(true);
        });
        shutdown
    }

    /// Set by sending `true` on the returned sender; dropping the sender
    /// sets it too.
    pub fn manual() -> (tokio::sync::watch::Sender<bool>, Self) {
        let (tx, rx) = tokio::sync::watch::channel(false);
        (tx, Self { rx })
    }

    /// Resolves once the stop is requested.
    pub async fn wait(&mut self) {
        let _ = self.rx.wait_for(|s| *s).await;
    }

    /// The request as a watch channel (`true` once set), for the tasks that
    /// take one (the simulated vehicle, the onboard bridge).
    pub fn receiver(&self) -> tokio::sync::watch::Receiver<bool> {
        self.rx.clone()
    }
}
