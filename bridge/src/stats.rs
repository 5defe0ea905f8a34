//! Rollouts per host: the periodic report line and the stats file.
//!
//! On the learner's host the bridge's tunnel subscribes to the rollouts service like the
//! learner, so it sees every local actor's rollouts (which it does not forward) as well as
//! every remote one (which it brings in). It counts them per actor id and maps the ids to hosts
//! with the [`HostTable`]: delivered rollouts, before the learner drops stale ones.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::backend::Counters;
use crate::hosts::HostTable;

/// One host's line of the report and the stats file.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct HostRow {
    /// Host name.
    pub host: String,
    /// Whether it is the learner's host.
    pub learner_host: bool,
    /// Its actor ids, `first..end`.
    pub actor_ids: String,
    /// Its actors.
    pub actors: u32,
    /// Its actors that delivered at least one rollout.
    pub actors_contributed: u32,
    /// Rollouts delivered to the learner's host.
    pub rollouts: u64,
    /// Whether its bridge is there now.
    pub present: bool,
}

/// The rows of every host, the learner's host first.
pub fn host_rows(table: &HostTable, counters: &Counters) -> Vec<HostRow> {
    let per = &counters.per_actor;
    let row = |host: &str, learner: bool, base: u32, count: u32, present: bool| {
        let ids = base..base + count;
        let contributed = ids
            .clone()
            .filter(|i| per.get(i).is_some_and(|c| c.rollouts > 0))
            .count() as u32;
        let rollouts = ids
            .clone()
            .map(|i| per.get(&i).map_or(0, |c| c.rollouts))
            .sum();
        HostRow {
            host: host.to_string(),
            learner_host: learner,
            actor_ids: format!("{}..{}", ids.start, ids.end),
            actors: count,
            actors_contributed: contributed,
            rollouts,
            present,
        }
    };
    let mut rows = vec![row(&table.learner_host, true, 0, table.local_actors, true)];
    for h in &table.remote {
        rows.push(row(&h.host, false, h.base, h.count, h.present));
    }
    rows
}

/// One line: `'gpu' 1/1 actors, 40 rollouts; 'robot' 4/4 actors, 160 rollouts`, with the
/// rollouts since `before` when given.
pub fn report_line(rows: &[HostRow], before: Option<&BTreeMap<String, u64>>) -> String {
    rows.iter()
        .map(|r| {
            let recent =
                before.map(|b| r.rollouts - b.get(&r.host).copied().unwrap_or(0).min(r.rollouts));
            let gone = if r.present { "" } else { " (gone)" };
            match recent {
                Some(n) => format!(
                    "'{}'{gone} {}/{} actors, {n} rollouts",
                    r.host, r.actors_contributed, r.actors
                ),
                None => format!(
                    "'{}'{gone} {}/{} actors, {} rollouts",
                    r.host, r.actors_contributed, r.actors, r.rollouts
                ),
            }
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// What the stats file holds.
#[derive(Debug, Serialize)]
pub struct StatsFile<'a> {
    /// One row per host.
    pub hosts: &'a [HostRow],
    /// Samples and events refused, by reason.
    pub refused: BTreeMap<&'static str, u64>,
    /// Services announced by peers that are not the run's (ignored).
    pub ignored_services: Vec<String>,
    /// Samples sent to and taken in from the other hosts.
    pub samples_sent: u64,
    /// Samples taken in from the other hosts.
    pub samples_received: u64,
}

/// Writes the stats file (atomically: a temporary file, then a rename).
pub fn write_stats(path: &Path, table: &HostTable, counters: &Counters) -> std::io::Result<()> {
    let rows = host_rows(table, counters);
    let file = StatsFile {
        hosts: &rows,
        refused: counters.refused.clone(),
        ignored_services: counters.ignored_services.iter().cloned().collect(),
        samples_sent: counters.sent,
        samples_received: counters.received,
    };
    let text = serde_json::to_string_pretty(&file).map_err(std::io::Error::other)?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n")?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::ActorCount;

    #[test]
    fn rows_group_actors_by_host() {
        let mut t = HostTable::learner("gpu", 1, 4);
        t.assign("robot", 4, None, "z", "i").unwrap();
        let mut c = Counters::default();
        c.per_actor.insert(
            0,
            ActorCount {
                rollouts: 5,
                remote: false,
            },
        );
        for id in [1, 2, 4] {
            c.per_actor.insert(
                id,
                ActorCount {
                    rollouts: 10,
                    remote: true,
                },
            );
        }
        let rows = host_rows(&t, &c);
        assert_eq!(rows.len(), 2);
        assert_eq!((rows[0].actors_contributed, rows[0].rollouts), (1, 5));
        assert_eq!((rows[1].actors_contributed, rows[1].rollouts), (3, 30));
        assert_eq!(rows[1].actor_ids, "1..5");
        let line = report_line(&rows, None);
        assert!(line.contains("'robot' 3/4 actors, 30 rollouts"), "{line}");
    }
}
