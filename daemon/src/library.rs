//! The goal library: named goals in SQLite, surviving restarts. Each goal is stored as the
//! exact bytes of its wire `GoalSpec` (plus searchable columns), in one transaction per write,
//! so a crash never leaves a half-written goal and a goal reads back byte for byte.

use std::path::Path;

use rusqlite::{params, Connection, OptionalExtension, TransactionBehavior};
use thiserror::Error;
use viservo_protocol::{text, GoalSpec, GOAL_SPEC_LAYOUT, NAME_LEN};

#[derive(Debug, Error)]
pub enum LibraryError {
    #[error("goal library database: {0}")]
    Sql(#[from] rusqlite::Error),
    #[error("cannot create the library directory {dir}: {source}")]
    Dir { dir: String, source: std::io::Error },
    #[error("a goal named `{0}` already exists (remove it first)")]
    Exists(String),
    #[error("invalid goal name: {0}")]
    InvalidName(&'static str),
    #[error("stored goal `{0}` is corrupt or of another protocol version")]
    Corrupt(String),
}

/// Checks a library name: 1..=64 bytes of UTF-8 without control characters.
pub fn check_name(name: &str) -> Result<(), LibraryError> {
    if name.is_empty() {
        return Err(LibraryError::InvalidName("empty"));
    }
    if name.len() > NAME_LEN {
        return Err(LibraryError::InvalidName("longer than 64 bytes"));
    }
    if name.chars().any(char::is_control) {
        return Err(LibraryError::InvalidName(
            "control characters are not allowed",
        ));
    }
    Ok(())
}

pub struct Library {
    conn: Connection,
}

impl Library {
    /// Opens (creating if needed) the database at `path`.
    pub fn open(path: &Path) -> Result<Self, LibraryError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| LibraryError::Dir {
                dir: dir.display().to_string(),
                source,
            })?;
        }
        let conn = Connection::open(path)?;
        Self::init(conn)
    }

    /// An in-memory library (tests).
    pub fn in_memory() -> Result<Self, LibraryError> {
        Self::init(Connection::open_in_memory()?)
    }

    fn init(conn: Connection) -> Result<Self, LibraryError> {
        // WAL + FULL sync: a committed goal survives a crash of the process and of the host;
        // an interrupted write is rolled back on the next open.
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.busy_timeout(std::time::Duration::from_secs(2))?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS goals (
                name TEXT PRIMARY KEY NOT NULL,
                -- GOAL_SPEC_LAYOUT of `spec` (the column's name predates that constant).
                protocol_version INTEGER NOT NULL,
                camera_id INTEGER NOT NULL,
                n_points INTEGER NOT NULL,
                created_unix_s INTEGER NOT NULL,
                metadata TEXT NOT NULL,
                spec BLOB NOT NULL
            );",
        )?;
        Ok(Self { conn })
    }

    /// Stores `spec` under `name` atomically; an error when the name is taken.
    pub fn add(&mut self, name: &str, spec: &GoalSpec) -> Result<(), LibraryError> {
        check_name(name)?;
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)?;
        let exists: Option<i64> = tx
            .query_row("SELECT 1 FROM goals WHERE name = ?1", [name], |r| r.get(0))
            .optional()?;
        if exists.is_some() {
            return Err(LibraryError::Exists(name.to_owned()));
        }
        tx.execute(
            "INSERT INTO goals (name, protocol_version, camera_id, n_points, created_unix_s, metadata, spec)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![
                name,
                GOAL_SPEC_LAYOUT,
                spec.camera_id,
                spec.goal.n_points,
                spec.created_unix_s as i64,
                text::decode_lossy(&spec.metadata),
                spec.as_bytes(),
            ],
        )?;
        tx.commit()?;
        Ok(())
    }

    /// The goal stored under `name`.
    pub fn get(&self, name: &str) -> Result<Option<GoalSpec>, LibraryError> {
        let row: Option<(u32, Vec<u8>)> = self
            .conn
            .query_row(
                "SELECT protocol_version, spec FROM goals WHERE name = ?1",
                [name],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        match row {
            None => Ok(None),
            Some((GOAL_SPEC_LAYOUT, bytes)) => GoalSpec::from_bytes(&bytes)
                .map(Some)
                .ok_or_else(|| LibraryError::Corrupt(name.to_owned())),
            Some(_) => Err(LibraryError::Corrupt(name.to_owned())),
        }
    }

    /// Deletes `name`; false when there was none.
    pub fn remove(&mut self, name: &str) -> Result<bool, LibraryError> {
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)?;
        let n = tx.execute("DELETE FROM goals WHERE name = ?1", [name])?;
        tx.commit()?;
        Ok(n > 0)
    }

    /// Every stored goal of camera `camera_id` with its name, in name order (the relay
    /// images of Mezouar Sec. 7.1 are retrieved among them). Goals of another layout
    /// version (`GOAL_SPEC_LAYOUT`) or corrupt ones are skipped: they cannot be relays.
    pub fn goals_of_camera(&self, camera_id: u32) -> Result<Vec<(String, GoalSpec)>, LibraryError> {
        let mut stmt = self.conn.prepare(
            "SELECT name, spec FROM goals WHERE camera_id = ?1 AND protocol_version = ?2 ORDER BY name",
        )?;
        let rows = stmt.query_map(params![camera_id, GOAL_SPEC_LAYOUT], |r| {
            Ok((r.get::<_, String>(0)?, r.get::<_, Vec<u8>>(1)?))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (name, bytes) = row?;
            if let Some(spec) = GoalSpec::from_bytes(&bytes) {
                out.push((name, spec));
            }
        }
        Ok(out)
    }

    /// Names in order from `offset` (at most `limit`), and the total count.
    pub fn list(&self, offset: usize, limit: usize) -> Result<(Vec<String>, usize), LibraryError> {
        let total: i64 = self
            .conn
            .query_row("SELECT COUNT(*) FROM goals", [], |r| r.get(0))?;
        let mut stmt = self
            .conn
            .prepare("SELECT name FROM goals ORDER BY name LIMIT ?1 OFFSET ?2")?;
        let names = stmt
            .query_map(params![limit as i64, offset as i64], |r| r.get(0))?
            .collect::<Result<Vec<String>, _>>()?;
        Ok((names, total as usize))
    }
}
