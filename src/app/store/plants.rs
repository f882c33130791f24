//! The `plants` table: user-defined models as their JSON, with the settings their uploads are
//! read with.

use super::{Effect, Store, StoreError};
use rusqlite::{OptionalExtension, params};

/// A user-defined plant. `model` is its JSON text, `upload` that of the settings its uploads
/// are read with.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantRow {
    /// The plant's unique name.
    pub name: String,
    /// A free text shown with it.
    pub description: Option<String>,
    /// The model's JSON text.
    pub model: String,
    /// When it was stored (Unix ms).
    pub created_at: i64,
    /// The JSON text of the settings its uploads are read with, if any.
    pub upload: Option<String>,
}

impl Store {
    /// Stores a new plant; [`StoreError::PlantExists`] when the name is taken.
    pub fn insert_plant(&self, plant: &PlantRow) -> Result<(), StoreError> {
        self.write(Effect::Grows, |writer| {
            let result = writer.execute(
                "INSERT INTO plants (name, description, model, created_at, upload) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![plant.name, plant.description, plant.model, plant.created_at, plant.upload],
            );
            match result {
                Err(rusqlite::Error::SqliteFailure(e, _)) if e.code == rusqlite::ErrorCode::ConstraintViolation => {
                    Err(StoreError::PlantExists(plant.name.clone()))
                }
                other => other.map(|_| ()).map_err(StoreError::from),
            }
        })
    }

    /// The plant `name`.
    pub fn plant(&self, name: &str) -> Result<Option<PlantRow>, StoreError> {
        Ok(self
            .reader()
            .query_row(
                "SELECT name, description, model, created_at, upload FROM plants WHERE name = ?1",
                [name],
                read_plant_row,
            )
            .optional()?)
    }

    /// Every stored plant, by name.
    pub fn list_plants(&self) -> Result<Vec<PlantRow>, StoreError> {
        let reader = self.reader();
        let rows = reader
            .prepare_cached("SELECT name, description, model, created_at, upload FROM plants ORDER BY name")?
            .query_map([], read_plant_row)?
            .collect::<Result<Vec<_>, _>>()?;
        Ok(rows)
    }

    /// Replaces the upload settings of plant `name` (`None` forgets them); `false` when there
    /// is no such plant.
    pub fn set_plant_upload(&self, name: &str, upload: Option<&str>) -> Result<bool, StoreError> {
        self.write(Effect::InPlace, |writer| {
            Ok(writer.execute("UPDATE plants SET upload = ?2 WHERE name = ?1", params![name, upload])? > 0)
        })
    }

    /// Deletes the plant `name`; false when there is none.
    pub fn delete_plant(&self, name: &str) -> Result<bool, StoreError> {
        self.write(Effect::Frees, |writer| Ok(writer.execute("DELETE FROM plants WHERE name = ?1", [name])? > 0))
    }
}

fn read_plant_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<PlantRow> {
    Ok(PlantRow {
        name: row.get(0)?,
        description: row.get(1)?,
        model: row.get(2)?,
        created_at: row.get(3)?,
        upload: row.get(4)?,
    })
}
