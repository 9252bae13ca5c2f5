//! Reader for PyTorch's zip checkpoints (`torch.save` since 1.6), written without Python.
//!
//! The archive holds `<name>/data.pkl` (a pickle naming every tensor and its storage) and one record per
//! storage at `<name>/data/<key>`. Only the pickle opcodes and globals that `torch.save(state_dict)` emits are
//! understood; anything else is refused by name, because a pickle can otherwise run arbitrary code.
//! Storage bytes are never read while parsing: tensors are gathered on demand, so converting a model holds
//! about one tensor (plus the memory-mapped file) at a time.

use crate::error::{Error, Result};
use crate::io::MappedFile;
use std::cell::RefCell;
use std::collections::HashMap;
use std::io::{Cursor, Read};
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;
use zip::ZipArchive;

/// A pickle larger than this is not a state_dict (the full model's is ~90 KB).
const MAX_PICKLE_BYTES: usize = 64 << 20;
/// Deepest container nesting accepted; state_dicts nest 3 deep.
const MAX_DEPTH: usize = 32;
/// Most values the VM stack or a memo may hold.
const MAX_STACK: usize = 1 << 20;
/// Most dimensions a tensor may have.
const MAX_RANK: usize = 16;

/// Element type of a checkpoint storage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// IEEE binary32.
    F32,
    /// IEEE binary16.
    F16,
    /// bfloat16.
    BF16,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 | DType::BF16 => 2,
        }
    }
}

/// One tensor of the checkpoint: a strided view into a storage record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PthTensor {
    /// state_dict key.
    pub name: String,
    /// Element type of the storage.
    pub dtype: DType,
    /// Shape.
    pub shape: Vec<usize>,
    /// Strides in elements.
    pub strides: Vec<usize>,
    /// Offset of element 0 in the storage, in elements.
    pub offset: usize,
    /// Storage record key (`data/<key>`); several tensors may share one.
    pub storage: String,
}

impl PthTensor {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Bytes of storage the view reaches (0 for an empty tensor); `None` on overflow.
    fn needed_bytes(&self) -> Option<usize> {
        if self.shape.contains(&0) {
            return Some(0);
        }
        let mut last = self.offset;
        for (&n, &s) in self.shape.iter().zip(&self.strides) {
            last = last.checked_add((n - 1).checked_mul(s)?)?;
        }
        last.checked_add(1)?.checked_mul(self.dtype.size())
    }
}

/// `AsRef<[u8]>` over a shared map, so the archive reader can be cloned cheaply per read.
#[derive(Clone)]
struct SharedMap(Arc<MappedFile>);

impl AsRef<[u8]> for SharedMap {
    fn as_ref(&self) -> &[u8] {
        &self.0
    }
}

/// An opened `.pth` checkpoint: the tensor list, with storage bytes read on demand.
pub struct PthCheckpoint {
    archive: ZipArchive<Cursor<SharedMap>>,
    prefix: String,
    tensors: Vec<PthTensor>,
    /// Record sizes by storage key, from the zip directory.
    record_sizes: HashMap<String, u64>,
    /// The last decompressed record, because views of one shared storage usually come in a row.
    cache: RefCell<Option<(String, Rc<Vec<u8>>)>>,
}

/// Reads a whole zip record to its end, which is where the zip reader compares the record's CRC-32 with
/// the directory's (a reader cut short with `take` never gets there, so a damaged record would pass); the
/// record's size was bounded by the caller from the directory. A mismatch is a named error.
fn read_checked(mut f: impl Read, name: &str, out: &mut Vec<u8>) -> Result<()> {
    f.read_to_end(out).map(|_| ()).map_err(|e| {
        if e.to_string().to_lowercase().contains("checksum") {
            Error::format(format!(
                "record {name}: CRC-32 mismatch: the checkpoint is damaged ({e})"
            ))
        } else {
            Error::format(format!("record {name}: {e}"))
        }
    })
}

impl PthCheckpoint {
    /// Opens `path` and parses its pickle (no tensor data is read yet).
    pub fn open(path: &Path) -> Result<Self> {
        let map = MappedFile::open(path)?;
        let shown = path.display().to_string();
        let bytes: &[u8] = &map;
        if !bytes.starts_with(b"PK") {
            let what = if bytes.first() == Some(&0x80) {
                "a legacy (pre-1.6, non-zip) PyTorch file; re-save it with torch.save in a current PyTorch"
            } else {
                "not a zip archive (wrong magic)"
            };
            return Err(Error::format(format!("{shown}: {what}")));
        }
        let archive = ZipArchive::new(Cursor::new(SharedMap(Arc::new(map)))).map_err(|e| {
            Error::format(format!("{shown}: truncated or damaged zip archive ({e})"))
        })?;
        let pkl = archive
            .file_names()
            .find(|n| *n == "data.pkl" || (n.ends_with("/data.pkl") && n.matches('/').count() == 1))
            .map(str::to_string)
            .ok_or_else(|| {
                Error::format(format!(
                    "{shown}: no <archive>/data.pkl record; not a PyTorch checkpoint"
                ))
            })?;
        let prefix = pkl.trim_end_matches("data.pkl").to_string();
        let mut ckpt = PthCheckpoint {
            archive,
            prefix,
            tensors: Vec::new(),
            record_sizes: HashMap::new(),
            cache: RefCell::new(None),
        };
        if let Ok(order) = ckpt.read_record_small(&format!("{}byteorder", ckpt.prefix)) {
            if order.as_slice() != b"little" {
                return Err(Error::format(format!(
                    "{shown}: byteorder record is {:?}; only little-endian checkpoints are supported",
                    String::from_utf8_lossy(&order)
                )));
            }
        }
        let data_dir = format!("{}data/", ckpt.prefix);
        for i in 0..ckpt.archive.len() {
            let f = ckpt
                .archive
                .by_index_raw(i)
                .map_err(|e| Error::format(format!("{shown}: zip entry {i}: {e}")))?;
            if let Some(key) = f.name().strip_prefix(&data_dir) {
                ckpt.record_sizes.insert(key.to_string(), f.size());
            }
        }
        let pickle = ckpt.read_record_small(&pkl)?;
        let tensors = parse_state_dict(&pickle).map_err(|e| match e {
            Error::Format(m) => Error::format(format!("{shown}: {pkl}: {m}")),
            other => other,
        })?;
        for t in &tensors {
            let available = ckpt.record_sizes.get(&t.storage).copied().ok_or_else(|| {
                Error::format(format!(
                    "{shown}: tensor {} refers to storage {:?}, which has no data/{} record",
                    t.name, t.storage, t.storage
                ))
            })?;
            let needed = t.needed_bytes().ok_or_else(|| {
                Error::format(format!(
                    "{shown}: tensor {}: shape {:?} x strides {:?} overflows",
                    t.name, t.shape, t.strides
                ))
            })?;
            if needed as u64 > available {
                return Err(Error::format(format!(
                    "{shown}: storage of tensor {} is too short: shape {:?}, strides {:?}, offset {} need {needed} bytes, record data/{} has {available}",
                    t.name, t.shape, t.strides, t.offset, t.storage
                )));
            }
        }
        ckpt.tensors = tensors;
        Ok(ckpt)
    }

    /// The tensors, in pickle (state_dict) order.
    pub fn tensors(&self) -> &[PthTensor] {
        &self.tensors
    }

    /// The tensor named `name`.
    pub fn tensor(&self, name: &str) -> Option<&PthTensor> {
        self.tensors.iter().find(|t| t.name == name)
    }

    /// Reads a whole small record (pickle, byteorder), bounded by [`MAX_PICKLE_BYTES`].
    fn read_record_small(&self, name: &str) -> Result<Vec<u8>> {
        let mut archive = self.archive.clone();
        let f = archive
            .by_name(name)
            .map_err(|e| Error::format(format!("record {name}: {e}")))?;
        if f.size() > MAX_PICKLE_BYTES as u64 {
            return Err(Error::format(format!(
                "record {name} is {} bytes, more than the {MAX_PICKLE_BYTES} accepted",
                f.size()
            )));
        }
        let mut out = Vec::new();
        read_checked(f, name, &mut out)?;
        Ok(out)
    }

    /// The first `needed` bytes of storage `key` (checked at open time to exist).
    fn storage_bytes(&self, key: &str, needed: usize) -> Result<Rc<Vec<u8>>> {
        if let Some((k, data)) = self.cache.borrow().as_ref() {
            if k == key && data.len() >= needed {
                return Ok(Rc::clone(data));
            }
        }
        let name = format!("{}data/{key}", self.prefix);
        let mut archive = self.archive.clone();
        let f = archive
            .by_name(&name)
            .map_err(|e| Error::format(format!("record {name}: {e}")))?;
        // Read the whole record (bounded by its directory size, already checked against the views) so
        // later views of the same storage hit the cache.
        let size = usize::try_from(f.size())
            .map_err(|_| Error::format(format!("record {name} too large")))?;
        let mut out = Vec::new();
        out.try_reserve_exact(size)
            .map_err(|_| Error::OutOfMemory(format!("record {name}: {size} bytes")))?;
        read_checked(f, &name, &mut out)?;
        if out.len() < needed {
            return Err(Error::format(format!(
                "record {name} holds {} bytes, fewer than the {needed} its tensors need",
                out.len()
            )));
        }
        let data = Rc::new(out);
        *self.cache.borrow_mut() = Some((key.to_string(), Rc::clone(&data)));
        Ok(data)
    }

    /// The tensor's values as f32 in row-major order, gathered through its strides and offset.
    pub fn read_f32(&self, t: &PthTensor) -> Result<Vec<f32>> {
        if t.shape.len() != t.strides.len() {
            return Err(Error::invalid(format!(
                "tensor {}: shape {:?} and strides {:?} differ in rank",
                t.name, t.shape, t.strides
            )));
        }
        let needed = t
            .needed_bytes()
            .ok_or_else(|| Error::format(format!("tensor {}: size overflows", t.name)))?;
        let numel = t.numel();
        let mut out = Vec::new();
        out.try_reserve_exact(numel)
            .map_err(|_| Error::OutOfMemory(format!("tensor {}: {numel} elements", t.name)))?;
        if numel == 0 {
            return Ok(out);
        }
        let data = self.storage_bytes(&t.storage, needed)?;
        let bytes: &[u8] = data.get(..needed).unwrap_or(&[]);
        let load = |e: usize| -> f32 {
            let o = e * t.dtype.size();
            match t.dtype {
                DType::F32 => bytes
                    .get(o..o + 4)
                    .map_or(f32::NAN, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                DType::F16 => bytes.get(o..o + 2).map_or(f32::NAN, |b| {
                    half::f16::from_le_bytes([b[0], b[1]]).to_f32()
                }),
                DType::BF16 => bytes.get(o..o + 2).map_or(f32::NAN, |b| {
                    half::bf16::from_le_bytes([b[0], b[1]]).to_f32()
                }),
            }
        };
        // Odometer over the index space: row-major output order, storage index from the strides.
        let rank = t.shape.len();
        let mut idx = vec![0usize; rank];
        let mut pos = t.offset;
        for _ in 0..numel {
            out.push(load(pos));
            for d in (0..rank).rev() {
                idx[d] += 1;
                pos += t.strides[d];
                if idx[d] < t.shape[d] {
                    break;
                }
                pos -= t.strides[d] * t.shape[d];
                idx[d] = 0;
            }
        }
        Ok(out)
    }
}

/// Value of the pickle VM. Containers are reference-counted so that BINGET of a big object is cheap.
// Scalar payloads are only read through `Debug`, to name unexpected values in errors.
#[allow(dead_code)]
#[derive(Debug, Clone)]
enum Val {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(Rc<str>),
    Bytes(usize),
    Tuple(Rc<Vec<Val>>, usize),
    List(Rc<Vec<Val>>, usize),
    Dict(Rc<Vec<(Val, Val)>>, usize),
    Global(Rc<str>),
    Storage(Rc<StorageRef>),
    Tensor(Rc<TensorRef>),
}

/// A tensor as the pickle built it: storage, offset, size, stride.
type TensorRef = (Rc<StorageRef>, usize, Vec<usize>, Vec<usize>);

#[derive(Debug)]
struct StorageRef {
    dtype: std::result::Result<DType, String>,
    key: String,
}

impl Val {
    fn depth(&self) -> usize {
        match self {
            Val::Tuple(_, d) | Val::List(_, d) | Val::Dict(_, d) => *d,
            _ => 0,
        }
    }
}

fn deepest<'a>(it: impl Iterator<Item = &'a Val>) -> Result<usize> {
    let d = it.map(Val::depth).max().unwrap_or(0) + 1;
    if d > MAX_DEPTH {
        return Err(Error::format(format!(
            "pickle nests deeper than {MAX_DEPTH} levels"
        )));
    }
    Ok(d)
}

fn make_tuple(items: Vec<Val>) -> Result<Val> {
    let d = deepest(items.iter())?;
    Ok(Val::Tuple(Rc::new(items), d))
}

/// Globals a state_dict pickle may name; anything else could execute code when loaded by PyTorch.
fn known_global(module: &str, name: &str) -> Result<Val> {
    let full = format!("{module}.{name}");
    let ok = matches!(
        full.as_str(),
        "torch._utils._rebuild_tensor_v2"
            | "torch._utils._rebuild_parameter"
            | "collections.OrderedDict"
            | "torch.FloatStorage"
            | "torch.HalfStorage"
            | "torch.BFloat16Storage"
            | "torch.DoubleStorage"
            | "torch.LongStorage"
            | "torch.IntStorage"
            | "torch.ShortStorage"
            | "torch.CharStorage"
            | "torch.ByteStorage"
            | "torch.BoolStorage"
            | "torch.storage.UntypedStorage"
            | "torch.UntypedStorage"
    );
    if ok {
        Ok(Val::Global(full.into()))
    } else {
        Err(Error::format(format!(
            "unknown global {full} in the pickle (not part of a state_dict)"
        )))
    }
}

fn storage_dtype(global: &str) -> std::result::Result<DType, String> {
    match global {
        "torch.FloatStorage" => Ok(DType::F32),
        "torch.HalfStorage" => Ok(DType::F16),
        "torch.BFloat16Storage" => Ok(DType::BF16),
        other => Err(other.to_string()),
    }
}

fn opcode_name(op: u8) -> &'static str {
    match op {
        b'i' => "INST",
        b'o' => "OBJ",
        0x81 => "NEWOBJ",
        0x92 => "NEWOBJ_EX",
        b'P' => "PERSID",
        b'I' => "INT",
        b'L' => "LONG",
        b'F' => "FLOAT",
        b'S' => "STRING",
        b'V' => "UNICODE",
        b'g' => "GET",
        b'p' => "PUT",
        b'd' => "DICT",
        b'l' => "LIST",
        b'x' => "PROTO5 bytearray",
        0x8b => "LONG4",
        0x82 => "EXT1",
        0x83 => "EXT2",
        0x84 => "EXT4",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x96 => "BYTEARRAY8",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        _ => "unknown",
    }
}

/// Byte cursor over the pickle with bounds-checked reads.
struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| {
                Error::format(format!(
                    "pickle truncated at byte {} (wanted {n} more)",
                    self.pos
                ))
            })?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn line(&mut self) -> Result<&'a str> {
        let rest = self.data.get(self.pos..).unwrap_or(&[]);
        let n = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| Error::format("pickle truncated inside GLOBAL"))?;
        let s = self.take(n)?;
        self.pos += 1;
        std::str::from_utf8(s).map_err(|_| Error::format("GLOBAL name is not UTF-8"))
    }
    fn str(&mut self, n: usize) -> Result<Rc<str>> {
        let s = self.take(n)?;
        std::str::from_utf8(s)
            .map(Rc::from)
            .map_err(|_| Error::format(format!("string at byte {} is not UTF-8", self.pos)))
    }
}

struct Vm {
    stack: Vec<Val>,
    marks: Vec<usize>,
    memo: HashMap<u32, Val>,
}

impl Vm {
    fn push(&mut self, v: Val) -> Result<()> {
        if self.stack.len() >= MAX_STACK {
            return Err(Error::format("pickle stack grows past its bound"));
        }
        self.stack.push(v);
        Ok(())
    }
    fn pop(&mut self) -> Result<Val> {
        self.stack
            .pop()
            .ok_or_else(|| Error::format("pickle pops an empty stack"))
    }
    fn top(&mut self) -> Result<&mut Val> {
        self.stack
            .last_mut()
            .ok_or_else(|| Error::format("pickle uses an empty stack"))
    }
    fn pop_mark(&mut self) -> Result<Vec<Val>> {
        let m = self
            .marks
            .pop()
            .ok_or_else(|| Error::format("pickle closes a MARK it never opened"))?;
        if m > self.stack.len() {
            return Err(Error::format("pickle MARK is above the stack"));
        }
        Ok(self.stack.split_off(m))
    }
    fn put(&mut self, i: u32) -> Result<()> {
        let v = self
            .stack
            .last()
            .cloned()
            .ok_or_else(|| Error::format("pickle memoizes an empty stack"))?;
        if self.memo.len() >= MAX_STACK {
            return Err(Error::format("pickle memo grows past its bound"));
        }
        self.memo.insert(i, v);
        Ok(())
    }
    fn get(&mut self, i: u32) -> Result<()> {
        let v = self
            .memo
            .get(&i)
            .cloned()
            .ok_or_else(|| Error::format(format!("pickle reads memo {i}, never written")))?;
        self.push(v)
    }
    fn set_items(&mut self, items: Vec<Val>) -> Result<()> {
        if items.len() % 2 != 0 {
            return Err(Error::format("SETITEMS with an odd number of values"));
        }
        let top = self.top()?;
        let Val::Dict(d, depth) = top else {
            return Err(Error::format("SETITEM(S) on something that is not a dict"));
        };
        let mut it = items.into_iter();
        let mut nd = *depth;
        let dm = Rc::make_mut(d);
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            nd = nd.max(v.depth() + 1).max(k.depth() + 1);
            dm.push((k, v));
        }
        if nd > MAX_DEPTH {
            return Err(Error::format(format!(
                "pickle nests deeper than {MAX_DEPTH} levels"
            )));
        }
        *depth = nd;
        Ok(())
    }
    fn append(&mut self, items: Vec<Val>) -> Result<()> {
        let top = self.top()?;
        let Val::List(l, depth) = top else {
            return Err(Error::format("APPEND(S) on something that is not a list"));
        };
        let nd = items.iter().map(|v| v.depth() + 1).fold(*depth, usize::max);
        if nd > MAX_DEPTH {
            return Err(Error::format(format!(
                "pickle nests deeper than {MAX_DEPTH} levels"
            )));
        }
        Rc::make_mut(l).extend(items);
        *depth = nd;
        Ok(())
    }
}

fn as_usize(v: &Val, what: &str) -> Result<usize> {
    match v {
        Val::Int(i) => usize::try_from(*i)
            .map_err(|_| Error::format(format!("{what} {i} is negative or too large"))),
        other => Err(Error::format(format!(
            "{what} is {other:?}, expected an integer"
        ))),
    }
}

fn as_usizes(v: &Val, what: &str) -> Result<Vec<usize>> {
    match v {
        Val::Tuple(items, _) if items.len() <= MAX_RANK => {
            items.iter().map(|x| as_usize(x, what)).collect()
        }
        other => Err(Error::format(format!(
            "{what} is {other:?}, expected a tuple of at most {MAX_RANK} integers"
        ))),
    }
}

fn reduce(func: Val, args: Val) -> Result<Val> {
    let Val::Global(g) = &func else {
        return Err(Error::format(format!(
            "REDUCE calls {func:?}, which is not a known global"
        )));
    };
    let Val::Tuple(a, _) = &args else {
        return Err(Error::format(format!(
            "REDUCE of {g} without an argument tuple"
        )));
    };
    match &**g {
        "collections.OrderedDict" => Ok(Val::Dict(Rc::new(Vec::new()), 1)),
        "torch._utils._rebuild_tensor_v2" => {
            if a.len() < 4 {
                return Err(Error::format(format!(
                    "_rebuild_tensor_v2 with {} arguments",
                    a.len()
                )));
            }
            let Val::Storage(s) = &a[0] else {
                return Err(Error::format(
                    "_rebuild_tensor_v2 without a storage (persistent id)",
                ));
            };
            let offset = as_usize(&a[1], "storage offset")?;
            let shape = as_usizes(&a[2], "tensor size")?;
            let strides = as_usizes(&a[3], "tensor stride")?;
            if shape.len() != strides.len() {
                return Err(Error::format(format!(
                    "tensor size {shape:?} and stride {strides:?} differ in rank"
                )));
            }
            Ok(Val::Tensor(Rc::new((Rc::clone(s), offset, shape, strides))))
        }
        "torch._utils._rebuild_parameter" => match a.first() {
            Some(t @ Val::Tensor(_)) => Ok(t.clone()),
            _ => Err(Error::format("_rebuild_parameter without a tensor")),
        },
        other => Err(Error::format(format!(
            "global {other} cannot be called here"
        ))),
    }
}

fn persistent_load(pid: Val) -> Result<Val> {
    let Val::Tuple(t, _) = &pid else {
        return Err(Error::format(format!(
            "persistent id {pid:?} is not a tuple"
        )));
    };
    match t.as_slice() {
        [Val::Str(tag), Val::Global(ty), Val::Str(key), _location, _numel, ..]
            if &**tag == "storage" =>
        {
            if key.is_empty() || key.contains('/') || key.contains("..") {
                return Err(Error::format(format!(
                    "storage key {key:?} is not a plain record name"
                )));
            }
            Ok(Val::Storage(Rc::new(StorageRef {
                dtype: storage_dtype(ty),
                key: key.to_string(),
            })))
        }
        _ => Err(Error::format(format!(
            "persistent id {pid:?} is not ('storage', type, key, location, numel)"
        ))),
    }
}

/// Runs the pickle and returns the state_dict's tensors in order.
fn parse_state_dict(data: &[u8]) -> Result<Vec<PthTensor>> {
    let mut r = Reader { data, pos: 0 };
    let mut vm = Vm {
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
    };
    let result = loop {
        let at = r.pos;
        let op = r.u8()?;
        match op {
            0x80 => {
                let p = r.u8()?;
                if p > 5 {
                    return Err(Error::format(format!(
                        "pickle protocol {p} is not supported"
                    )));
                }
            }
            0x95 => {
                r.u64()?;
            }
            b'}' => vm.push(Val::Dict(Rc::new(Vec::new()), 1))?,
            b']' => vm.push(Val::List(Rc::new(Vec::new()), 1))?,
            b')' => vm.push(Val::Tuple(Rc::new(Vec::new()), 1))?,
            b'(' => {
                if vm.marks.len() >= MAX_STACK {
                    return Err(Error::format("pickle MARK stack grows past its bound"));
                }
                vm.marks.push(vm.stack.len())
            }
            b'X' => {
                let n = r.u32()? as usize;
                let s = r.str(n)?;
                vm.push(Val::Str(s))?
            }
            0x8c => {
                let n = r.u8()? as usize;
                let s = r.str(n)?;
                vm.push(Val::Str(s))?
            }
            0x8d => {
                let n = usize::try_from(r.u64()?)
                    .map_err(|_| Error::format("BINUNICODE8 length too large"))?;
                let s = r.str(n)?;
                vm.push(Val::Str(s))?
            }
            b'C' => {
                let n = r.u8()? as usize;
                r.take(n)?;
                vm.push(Val::Bytes(n))?
            }
            b'B' => {
                let n = r.u32()? as usize;
                r.take(n)?;
                vm.push(Val::Bytes(n))?
            }
            b'q' => {
                let i = r.u8()?;
                vm.put(u32::from(i))?
            }
            b'r' => {
                let i = r.u32()?;
                vm.put(i)?
            }
            0x94 => {
                let i = u32::try_from(vm.memo.len()).map_err(|_| Error::format("memo overflow"))?;
                vm.put(i)?
            }
            b'h' => {
                let i = r.u8()?;
                vm.get(u32::from(i))?
            }
            b'j' => {
                let i = r.u32()?;
                vm.get(i)?
            }
            b'J' => {
                let v = r.u32()? as i32;
                vm.push(Val::Int(i64::from(v)))?
            }
            b'K' => {
                let v = r.u8()?;
                vm.push(Val::Int(i64::from(v)))?
            }
            b'M' => {
                let v = r.u16()?;
                vm.push(Val::Int(i64::from(v)))?
            }
            0x8a => {
                let n = r.u8()? as usize;
                let b = r.take(n)?;
                if n > 8 {
                    return Err(Error::format(format!(
                        "LONG1 of {n} bytes does not fit 64 bits"
                    )));
                }
                let neg = b.last().is_some_and(|&x| x & 0x80 != 0);
                let mut a = if neg { [0xffu8; 8] } else { [0u8; 8] };
                a[..n].copy_from_slice(b);
                vm.push(Val::Int(i64::from_le_bytes(a)))?
            }
            b'G' => {
                let b = r.take(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                vm.push(Val::Float(f64::from_be_bytes(a)))?
            }
            b'N' => vm.push(Val::None)?,
            0x88 => vm.push(Val::Bool(true))?,
            0x89 => vm.push(Val::Bool(false))?,
            b't' => {
                let items = vm.pop_mark()?;
                vm.push(make_tuple(items)?)?
            }
            0x85..=0x87 => {
                let n = usize::from(op - 0x84);
                if vm.stack.len() < n {
                    return Err(Error::format(format!(
                        "TUPLE{n} on a stack of {}",
                        vm.stack.len()
                    )));
                }
                let items = vm.stack.split_off(vm.stack.len() - n);
                vm.push(make_tuple(items)?)?
            }
            b's' => {
                let v = vm.pop()?;
                let k = vm.pop()?;
                vm.set_items(vec![k, v])?
            }
            b'u' => {
                let items = vm.pop_mark()?;
                vm.set_items(items)?
            }
            b'a' => {
                let v = vm.pop()?;
                vm.append(vec![v])?
            }
            b'e' => {
                let items = vm.pop_mark()?;
                vm.append(items)?
            }
            b'c' => {
                let module = r.line()?.to_string();
                let name = r.line()?;
                vm.push(known_global(&module, name)?)?
            }
            0x93 => {
                let name = vm.pop()?;
                let module = vm.pop()?;
                match (module, name) {
                    (Val::Str(m), Val::Str(n)) => vm.push(known_global(&m, &n)?)?,
                    _ => return Err(Error::format("STACK_GLOBAL without two strings")),
                }
            }
            b'R' => {
                let args = vm.pop()?;
                let func = vm.pop()?;
                vm.push(reduce(func, args)?)?
            }
            b'b' => {
                // State set on an OrderedDict (state_dict _metadata) or tensor: not needed, dropped.
                vm.pop()?;
                vm.top()?;
            }
            b'Q' => {
                let pid = vm.pop()?;
                vm.push(persistent_load(pid)?)?
            }
            b'0' => {
                vm.pop()?;
            }
            b'2' => {
                let v = vm.top()?.clone();
                vm.push(v)?
            }
            b'1' => {
                vm.pop_mark()?;
            }
            b'.' => break vm.pop()?,
            other => {
                return Err(Error::format(format!(
                    "unsupported pickle opcode {} (0x{other:02x}) at byte {at}",
                    opcode_name(other)
                )))
            }
        }
    };
    // `torch.save(tensor)` pickles the tensor itself: read it as one tensor named "".
    let items: Vec<(Val, Val)> = match result {
        Val::Dict(items, _) => items.iter().cloned().collect(),
        t @ Val::Tensor(_) => vec![(Val::Str(Rc::from("")), t)],
        other => {
            return Err(Error::format(format!(
                "the pickle holds {other:?}, not a state_dict or a tensor"
            )))
        }
    };
    let mut out = Vec::with_capacity(items.len());
    for (k, v) in items.iter() {
        let Val::Str(name) = k else {
            return Err(Error::format(format!(
                "state_dict key {k:?} is not a string"
            )));
        };
        let Val::Tensor(t) = v else {
            return Err(Error::format(format!(
                "state_dict entry {name} is not a tensor"
            )));
        };
        let (storage, offset, shape, strides) = &**t;
        let dtype = storage.dtype.clone().map_err(|ty| {
            Error::format(format!(
                "tensor {name}: unsupported dtype {ty} (float32, float16 and bfloat16 are read)"
            ))
        })?;
        out.push(PthTensor {
            name: name.to_string(),
            dtype,
            shape: shape.clone(),
            strides: strides.clone(),
            offset: *offset,
            storage: storage.key.clone(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsupported_opcode_is_named() {
        let err = parse_state_dict(b"\x80\x02}q\x00(X\x01\x00\x00\x00ai0\n").unwrap_err();
        assert!(err.message().contains("INST"), "{err}");
    }

    #[test]
    fn unknown_global_is_named() {
        let err = parse_state_dict(b"\x80\x02cos\nsystem\nq\x00.").unwrap_err();
        assert!(err.message().contains("os.system"), "{err}");
    }

    #[test]
    fn deep_nesting_is_refused() {
        let mut p = b"\x80\x02)".to_vec();
        p.extend(std::iter::repeat_n(0x85u8, 100));
        p.push(b'.');
        let err = parse_state_dict(&p).unwrap_err();
        assert!(err.message().contains("deeper"), "{err}");
    }

    #[test]
    fn a_bare_tensor_reads_as_one_tensor_named_empty() {
        // torch.save(torch.zeros(2, 3)): protocol 2, _rebuild_tensor_v2 of a persistent FloatStorage.
        let p = b"\x80\x02ctorch._utils\n_rebuild_tensor_v2\nq\x00((X\x07\x00\x00\x00storageq\x01\
ctorch\nFloatStorage\nq\x02X\x01\x00\x00\x000q\x03X\x03\x00\x00\x00cpuq\x04K\x06tq\x05QK\x00K\x02K\x03\
\x86q\x06K\x03K\x01\x86q\x07\x89ccollections\nOrderedDict\nq\x08)Rq\ttq\nRq\x0b.";
        let t = parse_state_dict(p).unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].name, "");
        assert_eq!(t[0].shape, [2, 3]);
        assert_eq!(t[0].strides, [3, 1]);
        assert_eq!(t[0].storage, "0");
        assert_eq!(t[0].dtype, DType::F32);
    }

    #[test]
    fn truncated_pickle_is_an_error() {
        let err = parse_state_dict(b"\x80\x02}X\xff\x00\x00\x00ab").unwrap_err();
        assert!(err.message().contains("truncated"), "{err}");
    }
}
