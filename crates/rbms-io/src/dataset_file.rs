//! The dataset file: CSV with a header naming every column, optionally
//! preceded by a line declaring the action set.
//!
//! ```text
//! # actions = [-1.0, 1.0]
//! episode,step,<state names>,action,reward,<next_ + state names>,terminated,truncated
//! 0,0,-1.52,0.031,1,-1,-1.49,0.032,0,0
//! ```
//!
//! `action` is the action's index in the action set; `terminated` and
//! `truncated` are `0`/`1` (or `true`/`false`). The `# actions` line (TOML
//! after the `#`) lists the action values; when present it must equal the
//! domain's set, so data logged with another command set is an error, not
//! a silent reinterpretation (the CLI applies it to domains whose action
//! set is configurable). Reading validates every field and reports the
//! file and line of the first problem.

use std::cell::RefCell;
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use rayon::prelude::*;

use rbms_core::dataset::{check_transition, EpisodeOrder};
use rbms_core::{Dataset, DatasetError, Task, Transition};

use crate::atomic::{write_atomically, WriteError};

#[derive(Debug, thiserror::Error)]
pub enum DatasetFileError {
    #[error("{path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: the file is empty (expected a header line)")]
    Empty { path: PathBuf },
    #[error("{path}: line 2: expected the header after the action declaration, found the end of the file")]
    NoHeader { path: PathBuf },
    #[error("{path}: line {line}: the header does not match the domain: expected `{expected}`, found `{found}`")]
    Header {
        path: PathBuf,
        line: u64,
        expected: String,
        found: String,
    },
    #[error("{path}: line 1: bad action declaration: {problem} (expected e.g. `# actions = [-1.0, 0.0, 1.0]`)")]
    Declaration { path: PathBuf, problem: String },
    #[error("{path}: line 1: the file declares actions {declared:?} but the domain's action set is {domain:?}")]
    Actions {
        path: PathBuf,
        declared: Vec<f64>,
        domain: Vec<f64>,
    },
    #[error("{path}: the file has a header but no transitions")]
    NoRows { path: PathBuf },
    #[error("{path}: line {line}: expected {expected} columns, found {found}")]
    Columns {
        path: PathBuf,
        line: u64,
        expected: usize,
        found: usize,
    },
    #[error("{path}: line {line}: column `{column}`: {problem}")]
    Field {
        path: PathBuf,
        line: u64,
        column: String,
        problem: String,
    },
    /// What the `csv` crate could not read, without its own position
    /// (counted from where it took over, not from the file's start).
    #[error("{path}: line {line}: {problem}")]
    Malformed {
        path: PathBuf,
        line: u64,
        problem: String,
    },
}

/// A `csv` error's problem, in the reader's terms and without the crate's
/// own record and byte numbers.
fn csv_problem(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::Utf8 { err, .. } => {
            format!("field {} is not valid UTF-8", err.field() + 1)
        }
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("expected {expected_len} fields, found {len}"),
        csv::ErrorKind::Io(io) => io.to_string(),
        _ => e.to_string(),
    }
}

/// The header for a task: the column names, in order.
pub fn header(task: &dyn Task) -> Vec<String> {
    let names = &task.state_space().names;
    let mut h = vec!["episode".to_string(), "step".to_string()];
    h.extend(names.iter().cloned());
    h.push("action".into());
    h.push("reward".into());
    h.extend(names.iter().map(|n| format!("next_{n}")));
    h.push("terminated".into());
    h.push("truncated".into());
    h
}

/// The `# actions = [...]` line for a task.
fn declaration(task: &dyn Task) -> String {
    let values: Vec<String> = task
        .actions()
        .values()
        .iter()
        .map(|v| format!("{v:?}"))
        .collect();
    format!("# actions = [{}]", values.join(", "))
}

/// Parse a `# actions = [...]` line (without its line end).
fn parse_declaration(path: &Path, line: &[u8]) -> Result<Vec<f64>, DatasetFileError> {
    let problem = |problem: String| DatasetFileError::Declaration {
        path: path.to_path_buf(),
        problem,
    };
    let text = std::str::from_utf8(line).map_err(|_| problem("not UTF-8".into()))?;
    let body = text.strip_prefix('#').unwrap_or(text);
    if !body.trim_start().starts_with("action") {
        return Err(problem(format!(
            "`{text}` is not one (a `#` first line is the action declaration; \
             dataset files hold no comments)"
        )));
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Declaration {
        actions: Vec<f64>,
    }
    // TOML's messages span lines; errors here are one line.
    let d: Declaration =
        toml::from_str(body).map_err(|e| problem(e.message().trim().replace('\n', "; ")))?;
    let supported = rbms_core::task::ACTION_COUNT_RANGE;
    if !supported.contains(&d.actions.len()) {
        return Err(problem(format!(
            "{} actions ({} to {} are supported)",
            d.actions.len(),
            supported.start(),
            supported.end()
        )));
    }
    if let Some(v) = d.actions.iter().find(|v| !v.is_finite()) {
        return Err(problem(format!("{v} is not finite")));
    }
    Ok(d.actions)
}

/// The input with its leading `#` declaration line (if any) split off.
struct Body<'a> {
    declared: Option<Vec<f64>>,
    rest: &'a [u8],
    /// The file's line number of `rest`'s first line.
    first_line: u64,
}

fn split_declaration<'a>(path: &Path, input: &'a [u8]) -> Result<Body<'a>, DatasetFileError> {
    // Spreadsheet exports often start with a UTF-8 byte order mark.
    let input = input.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(input);
    if input.first() != Some(&b'#') {
        return Ok(Body {
            declared: None,
            rest: input,
            first_line: 1,
        });
    }
    let end = input
        .iter()
        .position(|&b| b == b'\n')
        .unwrap_or(input.len());
    let line = input[..end].strip_suffix(b"\r").unwrap_or(&input[..end]);
    Ok(Body {
        declared: Some(parse_declaration(path, line)?),
        rest: input.get(end + 1..).unwrap_or_default(),
        first_line: 2,
    })
}

/// The action set a dataset file declares, reading only its first line;
/// `None` if it declares none.
pub fn declared_actions(path: &Path) -> Result<Option<Vec<f64>>, DatasetFileError> {
    let io = |source| DatasetFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut line = Vec::new();
    std::io::BufReader::new(std::fs::File::open(path).map_err(io)?)
        .read_until(b'\n', &mut line)
        .map_err(io)?;
    let line = line.strip_suffix(b"\n").unwrap_or(&line);
    Ok(split_declaration(path, line)?.declared)
}

/// Write a dataset (atomically).
pub fn write(path: &Path, task: &dyn Task, data: &Dataset) -> Result<(), WriteError> {
    write_atomically(path, |w| -> std::io::Result<()> {
        writeln!(w, "{}", declaration(task))?;
        writeln!(w, "{}", header(task).join(","))?;
        for t in data.iter() {
            write!(w, "{},{}", t.episode, t.step)?;
            for v in t.state {
                // `{}` on f64 prints the shortest string that round-trips.
                write!(w, ",{v}")?;
            }
            write!(w, ",{},{}", t.action, t.reward)?;
            for v in t.next_state {
                write!(w, ",{v}")?;
            }
            writeln!(w, ",{},{}", t.terminated as u8, t.truncated as u8)?;
        }
        Ok(())
    })
}

/// Read and validate a dataset for `task`, streaming: memory holds the
/// dataset and one batch of lines (8 MB), never the whole file.
pub fn read(path: &Path, task: &dyn Task) -> Result<Dataset, DatasetFileError> {
    let file = open(path)?;
    parse(path, file, task)
}

/// Read a dataset for `task` and hand each transition, checked as
/// [`Dataset::push`] checks it, to `each` without keeping any: memory
/// holds one batch of lines and its parsed records. Returns the number of transitions.
pub fn read_each(
    path: &Path,
    task: &dyn Task,
    each: impl FnMut(Transition<'_>),
) -> Result<usize, DatasetFileError> {
    let (dim, actions) = (task.state_dim(), task.actions().len());
    let mut count = 0;
    let mut each = each;
    let mut order = EpisodeOrder::default();
    parse_each(path, open(path)?, task, |t| {
        check_transition(dim, actions, count, &order, &t)?;
        order.record(&t);
        count += 1;
        each(t);
        Ok(())
    })?;
    Ok(count)
}

fn open(path: &Path) -> Result<std::io::BufReader<std::fs::File>, DatasetFileError> {
    let file = std::fs::File::open(path).map_err(|source| DatasetFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(std::io::BufReader::new(file))
}

/// The input the CSV reader has read but the [`LineCounter`] has not yet
/// passed: `bytes` starts at byte `base` of the input, and lines are counted
/// up to byte `counted`.
struct Window {
    bytes: Vec<u8>,
    base: usize,
    counted: usize,
}

/// Hands the input to the CSV reader, keeping a copy in the [`Window`] of
/// what the line counter still needs; bytes before its count are dropped
/// first, so the window stays about one read buffer long.
struct Tee<R> {
    inner: R,
    window: Rc<RefCell<Window>>,
}

impl<R: Read> Read for Tee<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let mut w = self.window.borrow_mut();
        let passed = w.counted - w.base;
        w.bytes.drain(..passed);
        w.base = w.counted;
        w.bytes.extend_from_slice(&buf[..n]);
        Ok(n)
    }
}

/// Counts lines up to increasing byte offsets. Line numbers come from the
/// raw bytes rather than the CSV reader, which miscounts around blank lines
/// and CRLF line ends.
struct LineCounter {
    window: Rc<RefCell<Window>>,
    line: u64,
}

impl LineCounter {
    /// The 1-based line of the record starting at `offset` (offsets must
    /// not decrease). The reader's offset may sit before the blank lines
    /// that precede a record; they are skipped.
    fn line_at(&mut self, offset: usize) -> u64 {
        let mut w = self.window.borrow_mut();
        let read = w.base + w.bytes.len();
        // Never before what is already counted (nor, on odd input, before
        // the window).
        let mut end = offset.clamp(w.counted, read);
        while end < read && matches!(w.bytes[end - w.base], b'\r' | b'\n') {
            end += 1;
        }
        if end > w.counted {
            let (from, to) = (w.counted - w.base, end - w.base);
            self.line += w.bytes[from..to].iter().filter(|&&b| b == b'\n').count() as u64;
            w.counted = end;
        }
        self.line
    }
}

/// Parse dataset CSV from `input` (a file's reader, or bytes in memory:
/// `&[u8]` reads as one), one buffer at a time; `path` is only used in
/// messages.
pub fn parse(
    path: &Path,
    input: impl BufRead,
    task: &dyn Task,
) -> Result<Dataset, DatasetFileError> {
    let mut data = Dataset::new(task.state_dim(), task.actions().len());
    parse_each(path, input, task, |t| data.push(t))?;
    Ok(data)
}

/// [`parse`], handing each transition to `sink`, whose error (a bad
/// transition) is reported at the transition's line; an input without
/// rows is an error.
///
/// The rows are read a batch of lines at a time, and a batch's blocks are
/// parsed side by side (`rayon`) and handed on in file order, so the
/// transitions and the first error are those of a serial read. From the
/// first block that is not plain (ASCII without quotes, `\r` only before
/// `\n`), the rest goes through the `csv` crate, which knows quoting and
/// `\r` line ends; plain lines read the same both ways (a test holds the
/// two to each other).
fn parse_each(
    path: &Path,
    input: impl BufRead,
    task: &dyn Task,
    sink: impl FnMut(Transition<'_>) -> Result<(), DatasetError>,
) -> Result<(), DatasetFileError> {
    parse_each_in(path, input, task, Chunking::DEFAULT, sink)
}

/// [`parse_each`] with the given batch and block sizes.
fn parse_each_in(
    path: &Path,
    mut input: impl BufRead,
    task: &dyn Task,
    chunking: Chunking,
    mut sink: impl FnMut(Transition<'_>) -> Result<(), DatasetError>,
) -> Result<(), DatasetFileError> {
    let p = || path.to_path_buf();
    let io = |source| DatasetFileError::Io { path: p(), source };
    let mut first = Vec::new();
    input.read_until(b'\n', &mut first).map_err(io)?;
    let Body {
        declared,
        rest,
        first_line,
    } = split_declaration(path, &first)?;
    if let Some(declared) = declared {
        if declared != task.actions().values() {
            return Err(DatasetFileError::Actions {
                path: p(),
                declared,
                domain: task.actions().values().to_vec(),
            });
        }
    }
    // Without a declaration, the first line is the header: read it again.
    let mut input = rest.chain(input);
    let expected = header(task);
    let (head, mut line) = read_header(&mut input, first_line).map_err(io)?;
    let Some(head) = head else {
        return Err(if first_line > 1 {
            DatasetFileError::NoHeader { path: p() }
        } else {
            DatasetFileError::Empty { path: p() }
        });
    };
    let found = header_fields(&head).map_err(|e| DatasetFileError::Malformed {
        path: p(),
        line,
        problem: csv_problem(&e),
    })?;
    if found != expected {
        return Err(DatasetFileError::Header {
            path: p(),
            line,
            expected: expected.join(","),
            found: found.join(","),
        });
    }
    line += 1;
    let fields = Fields {
        path,
        expected: &expected,
        dim: task.state_dim(),
    };
    let mut rows = 0usize;
    let mut batches = Batches::new(input, chunking.batch);
    loop {
        let batch = batches.next().map_err(io)?;
        if batch.is_empty() {
            break;
        }
        let blocks = split_blocks(batch, chunking.block);
        let counts: Vec<u64> = blocks
            .par_iter()
            .map(|b| newlines(&batch[b.clone()]))
            .collect();
        let starts: Vec<u64> = counts
            .iter()
            .map(|count| {
                let start = line;
                line += count;
                start
            })
            .collect();
        let parsed: Vec<Block> = blocks
            .par_iter()
            .zip(&starts)
            .map(|(b, &start)| fields.parse_plain(&batch[b.clone()], start))
            .collect();
        for (block, parsed) in blocks.iter().zip(parsed) {
            rows += parsed.rows.len();
            fields.hand_on(&parsed, &mut sink)?;
            match parsed.end {
                BlockEnd::Done => {}
                BlockEnd::Error(e) => return Err(*e),
                BlockEnd::NotPlain { line: at, offset } => {
                    let rest = batches.into_rest(block.start + offset);
                    rows += fields.parse_csv(rest, at, &mut sink)?;
                    return finish(path, rows);
                }
            }
        }
    }
    finish(path, rows)
}

fn finish(path: &Path, rows: usize) -> Result<(), DatasetFileError> {
    if rows == 0 {
        return Err(DatasetFileError::NoRows {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

/// The header line (its line end stripped) and its line number, past the
/// blank lines before it (which the `csv` crate also skips); `None` at the
/// end of the input.
fn read_header(input: &mut impl BufRead, mut line: u64) -> std::io::Result<(Option<Vec<u8>>, u64)> {
    loop {
        let mut head = Vec::new();
        if input.read_until(b'\n', &mut head)? == 0 {
            return Ok((None, line));
        }
        let text = head.strip_suffix(b"\n").unwrap_or(&head);
        let text = text.strip_suffix(b"\r").unwrap_or(text);
        if !text.is_empty() {
            return Ok((Some(text.to_vec()), line));
        }
        line += 1;
    }
}

/// The header's fields, trimmed, as the `csv` crate reads them (quotes
/// and all).
fn header_fields(head: &[u8]) -> Result<Vec<String>, csv::Error> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(head);
    let mut record = csv::StringRecord::new();
    reader.read_record(&mut record)?;
    Ok(record.iter().map(|f| f.trim().to_string()).collect())
}

/// Bytes read and parsed per batch, and per block within it: a batch
/// is what memory holds of the file, its blocks what runs side by side.
#[derive(Clone, Copy)]
struct Chunking {
    batch: usize,
    block: usize,
}

impl Chunking {
    const DEFAULT: Chunking = Chunking {
        batch: 8 << 20,
        block: 256 << 10,
    };
}

/// The input in batches of whole lines (the last may lack its line end).
struct Batches<R> {
    input: R,
    /// Bytes per batch.
    size: usize,
    buffer: Vec<u8>,
    /// Where the current batch ends in `buffer`; bytes after it are the
    /// start of the next one.
    end: usize,
}

impl<R: Read> Batches<R> {
    fn new(input: R, size: usize) -> Self {
        Self {
            input,
            size,
            buffer: Vec::new(),
            end: 0,
        }
    }

    /// The next batch; empty at the end of the input.
    fn next(&mut self) -> std::io::Result<&[u8]> {
        self.buffer.drain(..self.end);
        let mut eof = false;
        loop {
            let have = self.buffer.len();
            if eof || (have >= self.size && self.buffer.contains(&b'\n')) {
                break;
            }
            // A line longer than a batch reads on until it ends.
            let want = self.size.max(have) as u64;
            let n = (&mut self.input).take(want).read_to_end(&mut self.buffer)?;
            eof = (n as u64) < want;
        }
        self.end = if eof {
            self.buffer.len()
        } else {
            match self.buffer.iter().rposition(|&b| b == b'\n') {
                Some(i) => i + 1,
                None => self.buffer.len(),
            }
        };
        Ok(&self.buffer[..self.end])
    }

    /// The input from byte `from` of the current batch on.
    fn into_rest(mut self, from: usize) -> impl Read {
        self.buffer.drain(..from);
        std::io::Cursor::new(self.buffer).chain(self.input)
    }
}

/// `batch` cut at line ends into blocks of about `size` bytes.
fn split_blocks(batch: &[u8], size: usize) -> Vec<std::ops::Range<usize>> {
    let mut blocks = Vec::with_capacity(batch.len() / size + 1);
    let mut start = 0;
    while start < batch.len() {
        let line_end = batch
            .get(start + size..)
            .and_then(|r| r.iter().position(|&b| b == b'\n'));
        let end = line_end.map_or(batch.len(), |i| start + size + i + 1);
        blocks.push(start..end);
        start = end;
    }
    blocks
}

/// The length of `bytes`' plain prefix: up to its first byte that is not
/// ASCII, its first quote, or its first `\r` not before a `\n`.
fn plain_prefix(bytes: &[u8]) -> usize {
    let special = |b: u8| b == b'"' || b == b'\r' || !b.is_ascii();
    let mut at = 0;
    // Whole chunks at a time (a branch-free test the compiler vectorises),
    // then byte by byte within a chunk that holds a special byte.
    while at < bytes.len() {
        let chunk = &bytes[at..bytes.len().min(at + 64)];
        if !chunk.iter().fold(false, |any, &b| any | special(b)) {
            at += chunk.len();
            continue;
        }
        for (i, &b) in chunk.iter().enumerate() {
            let i = at + i;
            if special(b) && (b != b'\r' || bytes.get(i + 1) != Some(&b'\n')) {
                return i;
            }
        }
        at += chunk.len();
    }
    bytes.len()
}

fn newlines(bytes: &[u8]) -> u64 {
    bytes.iter().filter(|&&b| b == b'\n').count() as u64
}

/// One record's values other than the states.
struct Record {
    line: u64,
    episode: u32,
    step: u32,
    action: usize,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

/// A block's records (their states and next states in `values`, `2 dim`
/// per record) and how the block ended.
struct Block {
    rows: Vec<Record>,
    values: Vec<f64>,
    end: BlockEnd,
}

enum BlockEnd {
    /// Every line read.
    Done,
    /// The first bad record's error (after the records before it).
    Error(Box<DatasetFileError>),
    /// The line `line`, at byte `offset` of the block, is not plain.
    NotPlain { line: u64, offset: usize },
}

/// Reads records into transitions for one task: the conversions both
/// readers share.
struct Fields<'a> {
    path: &'a Path,
    expected: &'a [String],
    dim: usize,
}

impl Fields<'_> {
    fn field_error(&self, line: u64, i: usize, problem: String) -> DatasetFileError {
        DatasetFileError::Field {
            path: self.path.to_path_buf(),
            line,
            column: self.expected[i].clone(),
            problem,
        }
    }

    /// The record at `line` whose `count` fields `field` gives, its states
    /// appended to `values`.
    fn convert<'f>(
        &self,
        line: u64,
        count: usize,
        field: impl Fn(usize) -> &'f str,
        values: &mut Vec<f64>,
    ) -> Result<Record, DatasetFileError> {
        if count != self.expected.len() {
            return Err(DatasetFileError::Columns {
                path: self.path.to_path_buf(),
                line,
                expected: self.expected.len(),
                found: count,
            });
        }
        let err = |i: usize, problem: String| self.field_error(line, i, problem);
        let integer = |i: usize| -> Result<u64, DatasetFileError> {
            let s = field(i).trim();
            s.parse::<u64>()
                .map_err(|_| err(i, format!("`{s}` is not a non-negative integer")))
        };
        let real = |i: usize| -> Result<f64, DatasetFileError> {
            let s = field(i).trim();
            let v = s
                .parse::<f64>()
                .map_err(|_| err(i, format!("`{s}` is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(i, format!("`{s}` is not finite")))
            }
        };
        let flag = |i: usize| -> Result<bool, DatasetFileError> {
            match field(i).trim() {
                "0" | "false" => Ok(false),
                "1" | "true" => Ok(true),
                s => Err(err(i, format!("`{s}` is not 0/1"))),
            }
        };
        let dim = self.dim;
        let episode = integer(0)?;
        let step = integer(1)?;
        // Fields in file order, so the first bad one is reported.
        let start = values.len();
        values.resize(start + 2 * dim, 0.0);
        for d in 0..dim {
            values[start + d] = real(2 + d)?;
        }
        let action = integer(2 + dim)?;
        let reward = real(3 + dim)?;
        for d in 0..dim {
            values[start + dim + d] = real(4 + dim + d)?;
        }
        let terminated = flag(4 + 2 * dim)?;
        let truncated = flag(5 + 2 * dim)?;
        let too_big = |i: usize, v: u64| err(i, format!("{v} is too large"));
        Ok(Record {
            line,
            episode: u32::try_from(episode).map_err(|_| too_big(0, episode))?,
            step: u32::try_from(step).map_err(|_| too_big(1, step))?,
            action: usize::try_from(action).unwrap_or(usize::MAX),
            reward,
            terminated,
            truncated,
        })
    }

    /// Hands `block`'s records to `sink` in order; a transition `sink`
    /// rejects is reported at its line.
    fn hand_on(
        &self,
        block: &Block,
        sink: &mut impl FnMut(Transition<'_>) -> Result<(), DatasetError>,
    ) -> Result<(), DatasetFileError> {
        let dim = self.dim;
        for (r, values) in block.rows.iter().zip(block.values.chunks_exact(2 * dim)) {
            let t = Transition {
                episode: r.episode,
                step: r.step,
                state: &values[..dim],
                action: r.action,
                reward: r.reward,
                next_state: &values[dim..],
                terminated: r.terminated,
                truncated: r.truncated,
            };
            sink(t).map_err(|e| match e {
                DatasetError::Action { action, actions, .. } => self.field_error(
                    r.line,
                    2 + dim,
                    format!("action index {action} is out of range (the domain has {actions} actions: 0..{})", actions - 1),
                ),
                DatasetError::StepOrder {
                    episode,
                    step,
                    previous,
                    ..
                } => self.field_error(
                    r.line,
                    1,
                    format!(
                        "episode {episode}'s step {step} comes after its step {previous}; steps \
                         must increase within an episode (a line given twice, or out of order?)"
                    ),
                ),
                other => self.field_error(r.line, 0, other.to_string()),
            })?;
        }
        Ok(())
    }

    /// Parses a block of whole lines whose first is line `line`, up to its
    /// first bad record or first line that is not plain.
    fn parse_plain(&self, block: &[u8], mut line: u64) -> Block {
        let per_record = 16 * self.expected.len();
        let mut parsed = Block {
            rows: Vec::with_capacity(block.len() / per_record),
            values: Vec::with_capacity(block.len() / per_record * 2 * self.dim),
            end: BlockEnd::Done,
        };
        // The plain lines: those before the line holding the first byte
        // the `csv` crate reads otherwise.
        let special = plain_prefix(block);
        let plain_end = block[..special]
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |i| i + 1);
        let plain_end = if special == block.len() {
            block.len()
        } else {
            plain_end
        };
        // ASCII by construction; were it not, the `csv` crate reads it all.
        let Ok(text) = std::str::from_utf8(&block[..plain_end]) else {
            parsed.end = BlockEnd::NotPlain { line, offset: 0 };
            return parsed;
        };
        let mut fields: Vec<&str> = Vec::with_capacity(self.expected.len());
        // One pass over the bytes, cutting fields at commas and records at
        // line ends (both ASCII, so every cut is at a character boundary).
        let mut record_start = 0;
        let unended = (!text.is_empty() && !text.ends_with('\n')).then_some(text.len());
        let line_ends = text.bytes().enumerate().filter(|&(_, b)| b == b'\n');
        for end in line_ends.map(|(i, _)| i).chain(unended) {
            let record = &text[record_start..end];
            record_start = end + 1;
            let record = record.strip_suffix('\r').unwrap_or(record);
            if !record.is_empty() {
                fields.clear();
                let mut field_start = 0;
                for (i, b) in record.bytes().enumerate() {
                    if b == b',' {
                        fields.push(&record[field_start..i]);
                        field_start = i + 1;
                    }
                }
                fields.push(&record[field_start..]);
                match self.convert(line, fields.len(), |i| fields[i], &mut parsed.values) {
                    Ok(r) => parsed.rows.push(r),
                    Err(e) => {
                        parsed.values.truncate(parsed.rows.len() * 2 * self.dim);
                        parsed.end = BlockEnd::Error(Box::new(e));
                        return parsed;
                    }
                }
            }
            line += 1;
        }
        parsed.end = if plain_end == block.len() {
            BlockEnd::Done
        } else {
            BlockEnd::NotPlain {
                line,
                offset: plain_end,
            }
        };
        parsed
    }

    /// Reads the rest of the input, whose first line is line `first_line`,
    /// with the `csv` crate, handing each transition to `sink`; returns the
    /// number of records.
    fn parse_csv(
        &self,
        input: impl Read,
        first_line: u64,
        sink: &mut impl FnMut(Transition<'_>) -> Result<(), DatasetError>,
    ) -> Result<usize, DatasetFileError> {
        let window = Rc::new(RefCell::new(Window {
            bytes: Vec::new(),
            base: 0,
            counted: 0,
        }));
        let mut lines = LineCounter {
            window: window.clone(),
            line: first_line,
        };
        let input = Tee {
            inner: input,
            window,
        };
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .from_reader(input);
        let mut rows = 0;
        let mut one = Block {
            rows: Vec::with_capacity(1),
            values: Vec::with_capacity(2 * self.dim),
            end: BlockEnd::Done,
        };
        for record in reader.records() {
            let record = record.map_err(|e| {
                let line = e.position().map_or(0, |q| lines.line_at(q.byte() as usize));
                DatasetFileError::Malformed {
                    path: self.path.to_path_buf(),
                    line,
                    problem: csv_problem(&e),
                }
            })?;
            let line = record
                .position()
                .map_or(0, |q| lines.line_at(q.byte() as usize));
            one.rows.clear();
            one.values.clear();
            let r = self.convert(line, record.len(), |i| &record[i], &mut one.values)?;
            one.rows.push(r);
            self.hand_on(&one, sink)?;
            rows += 1;
        }
        Ok(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rbms_core::domains::mountain_car::{MountainCar, MountainCarConfig};

    fn car() -> MountainCar {
        MountainCar::new(MountainCarConfig::default()).unwrap()
    }

    fn err(text: &str) -> String {
        parse(Path::new("d.csv"), text.as_bytes(), &car())
            .unwrap_err()
            .to_string()
    }

    const HEAD: &str = "episode,step,x,v,action,reward,next_x,next_v,terminated,truncated\n";

    #[test]
    fn round_trip_and_errors() {
        let ok = format!("{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n0,1,-0.49,0.011,0,-1,-0.48,0.009,false,true\n");
        let d = parse(Path::new("d.csv"), ok.as_bytes(), &car()).unwrap();
        assert_eq!(d.len(), 2);
        assert!(d.get(1).truncated);
        assert!(err("").contains("empty"));
        assert!(err(HEAD).contains("no transitions"));
        assert!(err("episode,step,x,action\n").contains("header"));
        let e = err(&format!("{HEAD}0,0,-0.5,0.01,1,-1,-0.49\n"));
        assert!(e.contains("line 2") && e.contains("columns"), "{e}");
        let e = err(&format!("{HEAD}0,0,-0.5,abc,1,-1,-0.49,0.011,0,0\n"));
        assert!(e.contains("line 2") && e.contains("`v`"), "{e}");
        let e = err(&format!(
            "{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n0,0,NaN,0.01,1,-1,-0.49,0.011,0,0\n"
        ));
        assert!(
            e.contains("line 3") && e.contains("`x`") && e.contains("finite"),
            "{e}"
        );
        let e = err(&format!("{HEAD}0,0,-0.5,0.01,1,-1,inf,0.011,0,0\n"));
        assert!(e.contains("next_x"), "{e}");
        let e = err(&format!("{HEAD}0,0,-0.5,0.01,2,-1,-0.49,0.011,0,0\n"));
        assert!(e.contains("out of range") && e.contains("`action`"), "{e}");
        let e = err(&format!("{HEAD}0,0,-0.5,0.01,-1,-1,-0.49,0.011,0,0\n"));
        assert!(e.contains("`action`"), "{e}");
        let e = err(&format!("{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,2,0\n"));
        assert!(e.contains("terminated"), "{e}");
        // Blank lines and CRLF line ends do not shift the reported line.
        let e = err(&format!(
            "{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n\n\n0,0,-0.5,abc,1,-1,-0.49,0.011,0,0\n"
        ));
        assert!(e.contains("line 5"), "{e}");
        let crlf = format!(
            "{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n0,0,-0.5,abc,1,-1,-0.49,0.011,0,0\n"
        )
        .replace('\n', "\r\n");
        let e = err(&crlf);
        assert!(e.contains("line 3"), "{e}");
        // A byte that is not UTF-8 is reported at its line and field only
        // (the csv crate's own record and line count from where it took over).
        let mut bytes = format!("{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n").into_bytes();
        bytes.extend_from_slice(b"0,1,-0.5,\xff,1,-1,-0.49,0.011,0,0\n");
        let e = parse(Path::new("d.csv"), &bytes[..], &car())
            .unwrap_err()
            .to_string();
        assert_eq!(e, "d.csv: line 3: field 4 is not valid UTF-8");
        // An episode cannot go on past its terminal transition.
        let e = err(&format!(
            "{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,1,0\n0,1,-0.49,0.011,1,-1,-0.48,0.011,0,0\n"
        ));
        assert_eq!(
            e,
            "d.csv: line 3: column `episode`: transition 1: episode 0 goes on after it ended \
             (`terminated` is 1 at its step 0); give each episode its own id"
        );
        // Nor come back after other episodes (two logs numbered from 0).
        let e = err(&format!(
            "{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,1\n1,0,-0.5,0.01,1,-1,-0.49,0.011,0,1\n\
             0,0,-0.5,0.01,1,-1,-0.49,0.011,0,1\n"
        ));
        assert!(
            e.starts_with("d.csv: line 4: column `episode`: transition 2: episode 0 goes on after it ended (`truncated`"),
            "{e}"
        );
    }

    #[test]
    fn streamed_reading_sees_what_reading_stores_and_fails_alike() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.csv");
        let rows = "0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n3,7,0.2,-0.03,0,-1,0.19,-0.031,1,0\n";
        std::fs::write(&path, format!("{HEAD}{rows}")).unwrap();
        let stored = read(&path, &car()).unwrap();
        let mut seen = Dataset::new(2, 2);
        let n = read_each(&path, &car(), |t| seen.push(t).unwrap()).unwrap();
        assert_eq!((n, &seen), (2, &stored));
        // A bad row is the same error, naming its line, from either reader.
        let bad = format!("{HEAD}{rows}0,0,-0.5,0.01,2,-1,-0.49,0.011,0,0\n");
        std::fs::write(&path, bad).unwrap();
        let (a, b) = (
            read(&path, &car()).unwrap_err().to_string(),
            read_each(&path, &car(), |_| {}).unwrap_err().to_string(),
        );
        assert_eq!(a, b);
        assert!(a.contains("line 4") && a.contains("out of range"), "{a}");
        std::fs::write(&path, HEAD).unwrap();
        assert!(read_each(&path, &car(), |_| {})
            .unwrap_err()
            .to_string()
            .contains("no transitions"));
    }

    #[test]
    fn action_declaration() {
        let row = "0,0,-0.5,0.01,1,-1,-0.49,0.011,0,0\n";
        assert_eq!(declaration(&car()), "# actions = [-0.001, 0.001]");
        // Matching declarations are accepted, with or without CRLF and in
        // any TOML number form.
        for decl in ["# actions = [-0.001, 0.001]\n", "#actions=[-1e-3,1e-3]\r\n"] {
            let d = parse(
                Path::new("d.csv"),
                format!("{decl}{HEAD}{row}").as_bytes(),
                &car(),
            );
            assert_eq!(d.unwrap().len(), 1, "{decl}");
        }
        let e = err(&format!("# actions = [-1.0, 1.0]\n{HEAD}{row}"));
        assert!(
            e.contains("line 1") && e.contains("[-1.0, 1.0]") && e.contains("[-0.001, 0.001]"),
            "{e}"
        );
        for (bad, says) in [
            ("# actions = [1.0]", "1 actions"),
            ("# actions = [1.0, nan]", "not finite"),
            ("# action = [1.0, 2.0]", "unknown field `action`"),
            ("# actions = [1.0, 2.0", "invalid array; expected `]`"),
            ("# hello", "dataset files hold no comments"),
        ] {
            let e = err(&format!("{bad}\n{HEAD}{row}"));
            assert!(
                e.contains("d.csv: line 1") && e.contains(says),
                "{bad}: {e}"
            );
            assert!(!e.contains('\n'), "one line: {e}");
        }
        // After a declaration, line numbers still count from the file's top.
        let e = err(&format!(
            "# actions = [-0.001, 0.001]\n{HEAD}{row}0,0,-0.5,abc,1,-1,-0.49,0.011,0,0\n"
        ));
        assert!(e.contains("line 4"), "{e}");
        let e = err("# actions = [-0.001, 0.001]\nepisode,step\n");
        assert!(e.contains("line 2") && e.contains("header"), "{e}");
        // A file that ends after its declaration.
        for only in [
            "# actions = [-0.001, 0.001]",
            "# actions = [-0.001, 0.001]\n",
        ] {
            let e = err(only);
            assert!(e.contains("line 2") && e.contains("end of the file"), "{e}");
        }
        // A byte order mark is skipped, before a declaration or a header.
        for text in [
            format!("\u{feff}# actions = [-0.001, 0.001]\n{HEAD}{row}"),
            format!("\u{feff}{HEAD}{row}"),
        ] {
            assert_eq!(
                parse(Path::new("d.csv"), text.as_bytes(), &car())
                    .unwrap()
                    .len(),
                1
            );
        }
    }

    #[test]
    fn written_files_declare_their_actions_and_read_back() {
        let dir = std::env::temp_dir().join(format!("rbms-df-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("d.csv");
        let data = parse(
            Path::new("d.csv"),
            format!("{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,1\n").as_bytes(),
            &car(),
        )
        .unwrap();
        write(&path, &car(), &data).unwrap();
        assert_eq!(declared_actions(&path).unwrap(), Some(vec![-0.001, 0.001]));
        let back = read(&path, &car()).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back.get(0).next_state, data.get(0).next_state);
        std::fs::write(&path, format!("{HEAD}0,0,-0.5,0.01,1,-1,-0.49,0.011,0,1\n")).unwrap();
        assert_eq!(declared_actions(&path).unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// Garbage in, error out: the parser never panics, and anything it accepts
/// is a valid dataset. (The project's fuzzing: proptest-generated inputs
/// run in every CI build; see also `tests/` for hand-written bad files.)
#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;
    use rbms_core::domains::mountain_car::{MountainCar, MountainCarConfig};

    fn car() -> MountainCar {
        MountainCar::new(MountainCarConfig::default()).unwrap()
    }

    /// Rows mixing valid fields, numbers in odd forms and junk.
    fn field() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("0".to_string()),
            Just("1".to_string()),
            Just("-1".to_string()),
            Just("NaN".to_string()),
            Just("inf".to_string()),
            Just("".to_string()),
            Just("\"1\"".to_string()),
            Just("1e309".to_string()),
            Just("true".to_string()),
            (-1e3f64..1e3).prop_map(|v| v.to_string()),
            (0u64..u64::MAX).prop_map(|v| v.to_string()),
            "[ -~]{0,6}",
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        #[test]
        fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
            let _ = parse(Path::new("f.csv"), &bytes[..], &car());
        }

        #[test]
        fn structured_garbage_is_rejected_or_valid(
            rows in prop::collection::vec(prop::collection::vec(field(), 0..12), 0..8),
            with_header in any::<bool>(),
            crlf in any::<bool>(),
        ) {
            let task = car();
            let mut text = if with_header { header(&task).join(",") + "\n" } else { String::new() };
            for r in &rows {
                text.push_str(&r.join(","));
                text.push('\n');
            }
            if crlf {
                text = text.replace('\n', "\r\n");
            }
            match parse(Path::new("f.csv"), text.as_bytes(), &task) {
                Ok(d) => {
                    prop_assert!(!d.is_empty());
                    for t in d.iter() {
                        prop_assert!(t.state.iter().chain(t.next_state).all(|v| v.is_finite()));
                        prop_assert!(t.action < 2 && t.reward.is_finite());
                    }
                }
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(msg.starts_with("f.csv"), "{}", msg);
                }
            }
        }
    }

    /// What the `csv` crate alone reads from `text` (a header line, then
    /// records): the reference the batched reader is held to.
    fn read_by_csv(text: &[u8], task: &MountainCar) -> Result<Dataset, String> {
        let path = Path::new("f.csv");
        let cut = text.iter().position(|&b| b == b'\n').unwrap() + 1;
        let expected = header(task);
        let fields = Fields {
            path,
            expected: &expected,
            dim: task.state_dim(),
        };
        let mut data = Dataset::new(task.state_dim(), task.actions().len());
        let rows = fields
            .parse_csv(&text[cut..], 2, &mut |t| data.push(t))
            .map_err(|e| e.to_string())?;
        finish(path, rows).map_err(|e| e.to_string())?;
        Ok(data)
    }

    /// Fields and line ends, plain and not: quotes (around a comma or a
    /// line end), lone and doubled `\r`, non-ASCII text, blank lines.
    fn piece() -> impl Strategy<Value = String> {
        prop_oneof![
            4 => field(),
            4 => (-1e3f64..1e3).prop_map(|v| v.to_string()),
            1 => Just("\"0,1\"".to_string()),
            1 => Just("\"0\n0\"".to_string()),
            1 => Just("0\r".to_string()),
            1 => Just("\r0".to_string()),
            1 => Just("\u{e9}".to_string()),
            1 => Just(" 1\u{a0}".to_string()),
        ]
    }

    fn line_end() -> impl Strategy<Value = &'static str> {
        prop_oneof![6 => Just("\n"), 2 => Just("\r\n"), 1 => Just("\r"), 1 => Just("\n\n")]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(600))]

        /// The batched reader, whatever its batch and block sizes, reads
        /// what the `csv` crate reads, and fails at the same line with the
        /// same message: plain lines parsed side by side, the rest handed
        /// over at the first line that is not plain.
        #[test]
        fn batched_reading_is_the_csv_crates_reading(
            rows in prop::collection::vec(
                (prop::collection::vec(piece(), 10..=10), line_end(), any::<bool>()),
                1..30,
            ),
            valid in prop::collection::vec(any::<bool>(), 30),
            batch in 1usize..200,
            block in 1usize..64,
            last_end in any::<bool>(),
        ) {
            let task = car();
            let mut text = header(&task).join(",") + "\n";
            for (i, (pieces, end, _)) in rows.iter().enumerate() {
                if valid[i] {
                    // Mostly valid records, so reads get past the first line.
                    text.push_str(&format!("{i},0,-0.5,0.01,1,-1,-0.49,0.011,0,0"));
                } else {
                    text.push_str(&pieces.join(","));
                }
                if i + 1 < rows.len() || last_end {
                    text.push_str(end);
                }
            }
            let reference = read_by_csv(text.as_bytes(), &task);
            let mut data = Dataset::new(task.state_dim(), task.actions().len());
            let batched = parse_each_in(
                Path::new("f.csv"),
                text.as_bytes(),
                &task,
                Chunking { batch, block },
                |t| data.push(t),
            )
            .map(|()| data)
            .map_err(|e| e.to_string());
            prop_assert_eq!(batched, reference, "{:?}", text);
        }
    }
}
