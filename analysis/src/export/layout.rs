//! LeRobot v3.0's layout and its metadata files: the path templates, `meta/info.json`'s
//! features, `meta/tasks.parquet` with the pandas index metadata LeRobot's loader reads the
//! task text through, and Parquet tables written atomically.

use std::path::{Path, PathBuf};

use polars::prelude::*;
use serde_json::{Value, json};

use super::depth_quant::DepthQuantisation;
use super::encode::{ColourEncoding, GOP};

/// `codebase_version`.
pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per chunk folder (`DEFAULT_CHUNK_SIZE`).
pub const CHUNKS_SIZE: u32 = 1000;
/// A data file's size limit, MB (`DEFAULT_DATA_FILE_SIZE_IN_MB`).
pub const DATA_FILES_SIZE_IN_MB: u64 = 100;
/// A video file's size limit, MB (`DEFAULT_VIDEO_FILE_SIZE_IN_MB`).
pub const VIDEO_FILES_SIZE_IN_MB: u64 = 200;
/// `data_path`.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// `video_path`.
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// The colour video's feature.
pub const COLOUR_KEY: &str = "observation.images.color";
/// The depth video's feature.
pub const DEPTH_KEY: &str = "observation.images.depth";
/// The state feature.
pub const STATE_KEY: &str = "observation.state";
/// The action feature.
pub const ACTION_KEY: &str = "action";

/// A chunk and file index: the `chunk-CCC/file-FFF` of a data, video or episodes file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FileSlot {
    /// Chunk index.
    pub chunk: u32,
    /// File index in the chunk.
    pub file: u32,
}

impl FileSlot {
    /// The next file, in the next chunk after [`CHUNKS_SIZE`] files.
    pub fn next(self) -> FileSlot {
        if self.file + 1 >= CHUNKS_SIZE {
            FileSlot {
                chunk: self.chunk + 1,
                file: 0,
            }
        } else {
            FileSlot {
                chunk: self.chunk,
                file: self.file + 1,
            }
        }
    }

    /// `chunk-CCC/file-FFF.EXT`.
    pub fn relative(self, ext: &str) -> String {
        format!("chunk-{:03}/file-{:03}.{ext}", self.chunk, self.file)
    }
}

/// `data/chunk-CCC/file-FFF.parquet`.
pub fn data_file(root: &Path, slot: FileSlot) -> PathBuf {
    root.join("data").join(slot.relative("parquet"))
}

/// `videos/KEY/chunk-CCC/file-FFF.mp4`.
pub fn video_file(root: &Path, key: &str, slot: FileSlot) -> PathBuf {
    root.join("videos").join(key).join(slot.relative("mp4"))
}

/// `meta/episodes/chunk-000/file-000.parquet`.
pub fn episodes_file(root: &Path) -> PathBuf {
    root.join("meta/episodes")
        .join(FileSlot::default().relative("parquet"))
}

/// What the features of a dataset are.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureLayout {
    /// Frames a second.
    pub fps: u32,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// `observation.state`'s names.
    pub state_names: Vec<String>,
    /// `action`'s names.
    pub action_names: Vec<String>,
    /// The colour encoder.
    pub colour: ColourEncoding,
    /// The depth quantiser, when depth is exported.
    pub depth: Option<DepthQuantisation>,
}

impl FeatureLayout {
    /// `info.json`'s `features`.
    pub fn features(&self) -> Value {
        let (w, h, fps) = (self.width, self.height, self.fps);
        let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
        let mut f = serde_json::Map::new();
        f.insert(
            COLOUR_KEY.into(),
            json!({
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": self.colour.codec.name(),
                    "video.pix_fmt": "yuv420p",
                    "video.fps": fps,
                    "video.channels": 3,
                    "video.g": GOP,
                    "video.crf": self.colour.crf,
                    "video.preset": self.colour.codec.preset(),
                    "video.fast_decode": 0,
                    "video.extra_options": {},
                    "video.video_backend": "pyav",
                    "is_depth_map": false,
                    "has_audio": false
                }
            }),
        );
        if let Some(q) = &self.depth {
            f.insert(
                DEPTH_KEY.into(),
                json!({
                    "dtype": "video",
                    "shape": [h, w, 1],
                    "names": ["height", "width", "channels"],
                    "info": {
                        "video.height": h,
                        "video.width": w,
                        "video.codec": "hevc",
                        "video.pix_fmt": "gray12le",
                        "video.fps": fps,
                        "video.channels": 1,
                        "video.g": GOP,
                        "video.crf": 30,
                        "video.preset": super::encode::DEPTH_PRESET,
                        "video.fast_decode": 0,
                        "video.extra_options": {"x265-params": "lossless=1"},
                        "video.video_backend": "pyav",
                        "video.depth_min": q.depth_min_m,
                        "video.depth_max": q.depth_max_m,
                        "video.shift": q.shift_m,
                        "video.use_log": q.use_log,
                        "depth_unit": "mm",
                        "is_depth_map": true,
                        "has_audio": false
                    }
                }),
            );
        }
        f.insert(
            STATE_KEY.into(),
            json!({"dtype": "float32", "shape": [self.state_names.len()], "names": self.state_names}),
        );
        f.insert(
            ACTION_KEY.into(),
            json!({"dtype": "float32", "shape": [self.action_names.len()], "names": self.action_names}),
        );
        f.insert("timestamp".into(), scalar("float32"));
        f.insert("frame_index".into(), scalar("int64"));
        f.insert("episode_index".into(), scalar("int64"));
        f.insert("index".into(), scalar("int64"));
        f.insert("task_index".into(), scalar("int64"));
        Value::Object(f)
    }

    /// The video features' keys.
    pub fn video_keys(&self) -> Vec<&'static str> {
        let mut keys = vec![COLOUR_KEY];
        if self.depth.is_some() {
            keys.push(DEPTH_KEY);
        }
        keys
    }
}

/// Totals for `info.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Totals {
    /// Episodes.
    pub episodes: usize,
    /// Frames.
    pub frames: usize,
    /// Tasks.
    pub tasks: usize,
}

/// `meta/info.json`.
pub fn info_json(layout: &FeatureLayout, totals: Totals, robot_type: &str) -> Value {
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": totals.episodes,
        "total_frames": totals.frames,
        "total_tasks": totals.tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": layout.fps,
        "splits": {"train": format!("0:{}", totals.episodes)},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": layout.features(),
    })
}

/// The pandas metadata of a frame indexed by `task` (text) with one `task_index` column, as
/// pandas' `to_parquet` writes it: what makes `pandas.read_parquet` give the task text as
/// the index, which LeRobot's loader reads (`tasks.iloc[i].name`).
fn tasks_pandas_metadata() -> String {
    json!({
        "index_columns": ["task"],
        "column_indexes": [{
            "name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}
        }],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "softspin", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    })
    .to_string()
}

/// Why a metadata file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    /// A table could not be built or written.
    #[error("cannot write {path}: {source}")]
    Table {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

/// Writes `df` to `path` (Parquet, atomically), with `metadata` as key-value metadata and
/// the Arrow schema pyarrow would store (`ARROW:schema`: `string`, `list<item>`), so pyarrow,
/// pandas and Hugging Face `datasets` read the types LeRobot's own files have.
pub fn write_parquet(
    df: &mut DataFrame,
    path: &Path,
    metadata: &[(String, String)],
) -> Result<(), LayoutError> {
    let err = |source: Box<dyn std::error::Error + Send + Sync + 'static>| LayoutError::Table {
        path: path.into(),
        source,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.into()))?;
    }
    let schema = arrow_schema_of(df, metadata).map_err(|e| err(e.into()))?;
    let mut kv = vec![("ARROW:schema".to_string(), schema)];
    kv.extend(metadata.iter().cloned());
    crate::score::tables::write_table_with_metadata(df, path, &kv).map_err(|e| err(e.into()))
}

/// The Arrow type pyarrow gives a polars type (the types the export writes).
fn arrow_type(dtype: &DataType) -> Result<arrow_schema::DataType, String> {
    use arrow_schema::DataType as A;
    Ok(match dtype {
        DataType::Boolean => A::Boolean,
        DataType::Int64 => A::Int64,
        DataType::UInt32 => A::UInt32,
        DataType::Float32 => A::Float32,
        DataType::Float64 => A::Float64,
        DataType::String => A::Utf8,
        DataType::List(inner) => A::List(std::sync::Arc::new(arrow_schema::Field::new(
            "item",
            arrow_type(inner)?,
            true,
        ))),
        other => return Err(format!("no Arrow type for {other} in an export table")),
    })
}

/// `ARROW:schema`'s value: the schema (with `metadata`, which pyarrow reads from it, not
/// from the file's) as an IPC message, length-prefixed, base64.
fn arrow_schema_of(df: &DataFrame, metadata: &[(String, String)]) -> Result<String, String> {
    let fields: Vec<arrow_schema::Field> = df
        .columns()
        .iter()
        .map(|c| {
            Ok(arrow_schema::Field::new(
                c.name().as_str(),
                arrow_type(c.dtype())?,
                true,
            ))
        })
        .collect::<Result<_, String>>()?;
    let schema =
        arrow_schema::Schema::new_with_metadata(fields, metadata.iter().cloned().collect());
    let encoded = arrow_ipc::writer::IpcDataGenerator {}.schema_to_bytes_with_dictionary_tracker(
        &schema,
        &mut arrow_ipc::writer::DictionaryTracker::new(false),
        &arrow_ipc::writer::IpcWriteOptions::default(),
    );
    let mut bytes = vec![255_u8, 255, 255, 255];
    bytes.extend_from_slice(&(encoded.ipc_message.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&encoded.ipc_message);
    Ok(base64(&bytes))
}

/// Standard base64 with padding.
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(char::from(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// `meta/tasks.parquet`: `task_index` and the `task` text, indexed by the text.
pub fn write_tasks(root: &Path, tasks: &[String]) -> Result<(), LayoutError> {
    let path = root.join("meta/tasks.parquet");
    let mut df = DataFrame::new(
        tasks.len(),
        vec![
            Column::new(
                "task_index".into(),
                (0..tasks.len() as i64).collect::<Vec<i64>>(),
            ),
            Column::new("task".into(), tasks.to_vec()),
        ],
    )
    .map_err(|e| LayoutError::Table {
        path: path.clone(),
        source: e.into(),
    })?;
    write_parquet(
        &mut df,
        &path,
        &[("pandas".into(), tasks_pandas_metadata())],
    )
}

/// A `List(Float32)` column of one vector per row.
pub fn f32_lists(name: &str, rows: &[Vec<f32>]) -> Column {
    let series: Vec<Series> = rows
        .iter()
        .map(|r| Series::new(PlSmallStr::EMPTY, r.as_slice()))
        .collect();
    Column::new(name.into(), series)
}

/// A `List(Float64)` column of one vector per row.
pub fn f64_lists(name: &str, rows: &[Vec<f64>]) -> Column {
    let series: Vec<Series> = rows
        .iter()
        .map(|r| Series::new(PlSmallStr::EMPTY, r.as_slice()))
        .collect();
    Column::new(name.into(), series)
}

/// A `List(List(List(Float64)))` column: per row, one `[[v]]` per channel (shape `[C,1,1]`).
pub fn channel_lists(name: &str, rows: &[Vec<f64>]) -> Column {
    let series: Vec<Series> = rows
        .iter()
        .map(|r| {
            let per_channel: Vec<Series> = r
                .iter()
                .map(|&v| {
                    let inner = Series::new(PlSmallStr::EMPTY, &[v]);
                    Series::new(PlSmallStr::EMPTY, &[inner])
                })
                .collect();
            Series::new(PlSmallStr::EMPTY, per_channel)
        })
        .collect();
    Column::new(name.into(), series)
}
