//! Who else is there: the other stations' liveliness tokens (alive,
//! capacity, full) and their claims, kept in the shared roster from which
//! the ownership rule decides; this station's own tokens; and its `full`
//! token while no command slot is free.

use super::error::{StationError, declare_err};
use crate::wire::keys::{Keys, StationToken};
use crate::wire::ownership::Roster;
use std::sync::Arc;
use tokio::sync::watch;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

/// Apply `edit` to a copy of the shared roster and publish the copy when
/// `edit` says it changed something; returns whether it did.
pub(super) fn edit_roster(roster: &watch::Sender<Arc<Roster>>, edit: impl FnOnce(&mut Roster) -> bool) -> bool {
    roster.send_if_modified(|r| {
        let mut next = (**r).clone();
        let changed = edit(&mut next);
        if changed {
            *r = Arc::new(next);
        }
        changed
    })
}

/// Subscribe to the other stations' tokens and claims (with history), each
/// change copied into `roster`.
pub(super) async fn declare_subscribers(
    session: &zenoh::Session,
    keys: &Keys,
    own: &str,
    roster: &Arc<watch::Sender<Arc<Roster>>>,
) -> Result<Vec<Subscriber<()>>, StationError> {
    let stations = {
        let (k, own, roster) = (keys.clone(), own.to_owned(), roster.clone());
        session
            .liveliness()
            .declare_subscriber(keys.all_station_tokens())
            .history(true)
            .callback(move |sample| {
                let Some((name, token)) = k.parse_station_token(sample.key_expr().as_str()) else {
                    return;
                };
                if name == own {
                    return;
                }
                let put = sample.kind() == SampleKind::Put;
                let changed = edit_roster(&roster, |next| match token {
                    StationToken::Alive => next.set_alive(name, put),
                    StationToken::Capacity(n) => next.set_capacity(name, put.then_some(n)),
                    StationToken::Full => next.set_full(name, put),
                    StationToken::Saturated => next.set_saturated(name, put),
                });
                if changed {
                    tracing::info!(station = name, ?token, present = put, "station membership changed");
                }
            })
            .await
            .map_err(|e| declare_err(&keys.all_station_tokens(), e))?
    };
    let claims = {
        let (k, roster) = (keys.clone(), roster.clone());
        session
            .liveliness()
            .declare_subscriber(keys.all_claims())
            .history(true)
            .callback(move |sample| {
                let Some((id, station, term)) = k.parse_claim(sample.key_expr().as_str()) else {
                    return;
                };
                let put = sample.kind() == SampleKind::Put;
                edit_roster(&roster, |next| next.set_claim(id, station, term, put));
            })
            .await
            .map_err(|e| declare_err(&keys.all_claims(), e))?
    };
    Ok(vec![stations, claims])
}

/// Declare this station's own tokens: alive, and its capacity.
pub(super) async fn declare_tokens(
    session: &zenoh::Session,
    keys: &Keys,
    name: &str,
    capacity: u32,
) -> Result<Vec<LivelinessToken>, StationError> {
    let alive = session
        .liveliness()
        .declare_token(keys.station_alive(name))
        .await
        .map_err(|e| declare_err(&keys.station_alive(name), e))?;
    let capacity_token = session
        .liveliness()
        .declare_token(keys.station_capacity(name, capacity))
        .await
        .map_err(|e| declare_err(&keys.station_capacity(name, capacity), e))?;
    Ok(vec![alive, capacity_token])
}

/// Hold the token `key` while `flag` is true, until `stop`: the `full`
/// token while no slot is free, the `saturated` token while the station
/// drops more than its share of frames. `on` and `off` are logged as it
/// comes and goes.
pub(super) fn spawn_flag_token(
    session: zenoh::Session,
    key: String,
    mut flag: watch::Receiver<bool>,
    (on, off): (&'static str, &'static str),
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut token = None;
        loop {
            let now = *flag.borrow_and_update();
            if now && token.is_none() {
                match session.liveliness().declare_token(&key).await {
                    Ok(t) => {
                        tracing::info!("{on}");
                        token = Some(t);
                    }
                    Err(e) => tracing::warn!(%key, "cannot declare the token: {e}"),
                }
            } else if !now && let Some(t) = token.take() {
                tracing::info!("{off}");
                let _ = t.undeclare().await;
            }
            tokio::select! {
                r = flag.changed() => if r.is_err() { break },
                _ = stop.changed() => break,
            }
        }
        if let Some(t) = token {
            let _ = t.undeclare().await;
        }
    })
}
