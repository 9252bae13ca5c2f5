//! The CLIP tokenizer of the diffusion pipelines' text encoder: transformers 4.42 `CLIPTokenizer` (the slow
//! Python one) as it runs without `ftfy` installed, read from a pipeline's `tokenizer/` folder.
//!
//! As transformers computes it: the text is split on the added tokens first (every entry of
//! `added_tokens_decoder` plus the bos/eos/unk/pad tokens, longest match at the earliest position; they map
//! straight to their ids, so a `!` in a prompt becomes the pad id when `!` is the pad token, as in SD2's
//! tokenizer). Every other piece goes through `BasicTokenizer(strip_accents=False, do_split_on_punc=False)`:
//! control characters dropped, whitespace collapsed, spaces around CJK ideographs, lowercased; then the CLIP
//! pre-tokenisation pattern (`<|startoftext|>|<|endoftext|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|
//! [^\s\p{L}\p{N}]+`, matched by hand here), GPT-2's `bytes_to_unicode` on the UTF-8 bytes of each piece, and
//! BPE over the `merges.txt` ranks with `</w>` on the last symbol. Unknown symbols take the unk id. The ids
//! are `bos + tokens + eos`, the tokens truncated so that this fits `model_max_length`, padded with the pad
//! id to `model_max_length` (`padding="max_length", truncation=True`, as the pipelines call it).
//!
//! Without Unicode tables two steps are approximations outside ASCII: `\p{L}` is `char::is_alphabetic`
//! minus numeric characters (it also takes combining marks with the Alphabetic property), and the NFC
//! normalisation `BasicTokenizer` applies is not done (text already in NFC, as typed text almost always is,
//! is unaffected).

use crate::error::{Error, Result};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// The vocabulary file inside a `tokenizer/` folder.
pub const VOCAB_FILE: &str = "vocab.json";
/// The merges file inside a `tokenizer/` folder.
pub const MERGES_FILE: &str = "merges.txt";
/// The tokenizer settings inside a `tokenizer/` folder.
pub const CONFIG_FILE: &str = "tokenizer_config.json";
/// The optional special-token map inside a `tokenizer/` folder (read where the config lacks a token).
pub const SPECIAL_TOKENS_FILE: &str = "special_tokens_map.json";

/// CLIP's tokenizer keeps at most this many merges (`49152 - 256 - 2`), as transformers slices them.
const MAX_MERGES: usize = 49152 - 256 - 2;

/// A CLIP BPE tokenizer.
#[derive(Debug, Clone)]
pub struct Tokenizer {
    vocab: HashMap<String, u32>,
    ranks: HashMap<(String, String), usize>,
    /// Added tokens (content, id), longest first so the first match at a position is the longest.
    added: Vec<(String, u32)>,
    byte_enc: [char; 256],
    bos: u32,
    eos: u32,
    pad: u32,
    unk: u32,
    max_len: usize,
}

/// GPT-2's `bytes_to_unicode`: printable Latin-1 bytes map to themselves, the other 68 bytes to U+0100...
pub fn bytes_to_unicode() -> [char; 256] {
    let mut out = ['\0'; 256];
    let keep =
        |b: u32| (33..=126).contains(&b) || (161..=172).contains(&b) || (174..=255).contains(&b);
    let mut n = 0u32;
    for b in 0..256u32 {
        let c = if keep(b) {
            b
        } else {
            n += 1;
            255 + n
        };
        // Every value is below 0x180, a valid scalar value.
        out[b as usize] = char::from_u32(c).unwrap_or('\u{fffd}');
    }
    out
}

fn is_letter(c: char) -> bool {
    c.is_alphabetic() && !c.is_numeric()
}

fn is_other(c: char) -> bool {
    !c.is_whitespace() && !is_letter(c) && !c.is_numeric()
}

/// The CLIP pre-tokenisation pattern, as Python's `regex.findall` with IGNORECASE applies it to lowercased
/// text: at each position the first alternative that matches wins; whitespace between matches is skipped.
pub fn pretokenize(text: &str) -> Vec<&str> {
    const LITERALS: [&str; 9] = [
        "<|startoftext|>",
        "<|endoftext|>",
        "'s",
        "'t",
        "'re",
        "'ve",
        "'m",
        "'ll",
        "'d",
    ];
    let mut out = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let rest = &text[i..];
        let Some(c) = rest.chars().next() else { break };
        let len = if let Some(l) = LITERALS.iter().find(|l| {
            rest.as_bytes()
                .get(..l.len())
                .is_some_and(|b| b.eq_ignore_ascii_case(l.as_bytes()))
        }) {
            l.len()
        } else if is_letter(c) {
            rest.find(|x: char| !is_letter(x)).unwrap_or(rest.len())
        } else if c.is_numeric() {
            c.len_utf8()
        } else if is_other(c) {
            rest.find(|x: char| !is_other(x)).unwrap_or(rest.len())
        } else {
            // Whitespace: no alternative matches here.
            i += c.len_utf8();
            continue;
        };
        out.push(&rest[..len]);
        i += len;
    }
    out
}

/// Control and format characters `BasicTokenizer._clean_text` drops (tab, newline and carriage return are
/// whitespace instead); the format characters are the ones seen in practice (zero-width, BOM, soft hyphen).
fn dropped(c: char) -> bool {
    if matches!(c, '\t' | '\n' | '\r') {
        return false;
    }
    c == '\0'
        || c == '\u{fffd}'
        || c.is_control()
        || matches!(c, '\u{ad}' | '\u{200b}'..='\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2060}'..='\u{2064}' | '\u{feff}')
}

/// The CJK ideograph blocks `BasicTokenizer._is_chinese_char` puts spaces around.
fn is_cjk(c: char) -> bool {
    matches!(c as u32,
        0x4E00..=0x9FFF | 0x3400..=0x4DBF | 0x20000..=0x2A6DF | 0x2A700..=0x2B73F
        | 0x2B740..=0x2B81F | 0x2B820..=0x2CEAF | 0xF900..=0xFAFF | 0x2F800..=0x2FA1F)
}

/// `" ".join(BasicTokenizer(strip_accents=False, do_split_on_punc=False).tokenize(text))`, without NFC.
pub fn basic_clean(text: &str) -> String {
    let mut s = String::with_capacity(text.len() + 8);
    for c in text.chars().filter(|&c| !dropped(c)) {
        if is_cjk(c) {
            s.push(' ');
            s.push(c);
            s.push(' ');
        } else if c.is_whitespace() {
            s.push(' ');
        } else {
            s.push(c);
        }
    }
    s.split_whitespace()
        .map(str::to_lowercase)
        .collect::<Vec<_>>()
        .join(" ")
}

/// A special token in a tokenizer config: a plain string or an `AddedToken` object with `content`.
fn token_content(v: &Value) -> Option<&str> {
    v.as_str()
        .or_else(|| v.get("content").and_then(Value::as_str))
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path.display(), e))
}

fn read_json(path: &Path) -> Result<Value> {
    serde_json::from_str(&read_text(path)?)
        .map_err(|e| Error::format(format!("{}: not valid JSON: {e}", path.display())))
}

impl Tokenizer {
    /// Loads a `tokenizer/` folder: `vocab.json`, `merges.txt` and `tokenizer_config.json` (plus
    /// `special_tokens_map.json` when present). A missing or malformed file, a special token with no id, and
    /// a missing or bad `model_max_length` are named errors.
    pub fn load(dir: &Path) -> Result<Tokenizer> {
        if !dir.is_dir() {
            return Err(Error::invalid(format!(
                "tokenizer folder {} does not exist or is not a folder",
                dir.display()
            )));
        }
        let vocab_path = dir.join(VOCAB_FILE);
        let vocab_json = read_json(&vocab_path)?;
        let shown = vocab_path.display();
        let obj = vocab_json
            .as_object()
            .ok_or_else(|| Error::format(format!("{shown}: expected an object of token -> id")))?;
        let mut vocab = HashMap::with_capacity(obj.len());
        for (k, v) in obj {
            let id = v
                .as_u64()
                .and_then(|i| u32::try_from(i).ok())
                .ok_or_else(|| {
                    Error::format(format!("{shown}: token {k:?} has id {v}, not a u32"))
                })?;
            vocab.insert(k.clone(), id);
        }
        let merges_path = dir.join(MERGES_FILE);
        let ranks = Self::parse_merges(
            &read_text(&merges_path)?,
            &merges_path.display().to_string(),
        )?;
        let cfg_path = dir.join(CONFIG_FILE);
        let cfg = read_json(&cfg_path)?;
        let map_path = dir.join(SPECIAL_TOKENS_FILE);
        let map = if map_path.is_file() {
            read_json(&map_path)?
        } else {
            Value::Null
        };
        let shown = cfg_path.display().to_string();
        let max_len = match cfg.get("model_max_length").and_then(Value::as_u64) {
            Some(n) if (2..=1 << 20).contains(&n) => n as usize,
            _ => {
                return Err(Error::format(format!(
                    "{shown}: model_max_length = {}: expected an integer in 2..=1048576",
                    cfg.get("model_max_length").unwrap_or(&Value::Null)
                )))
            }
        };
        let mut added: Vec<(String, u32)> = Vec::new();
        if let Some(dec) = cfg.get("added_tokens_decoder") {
            let dec = dec.as_object().ok_or_else(|| {
                Error::format(format!("{shown}: added_tokens_decoder is not an object"))
            })?;
            for (id, t) in dec {
                let bad =
                    || Error::format(format!("{shown}: added_tokens_decoder entry {id:?} = {t}"));
                let id: u32 = id.parse().map_err(|_| bad())?;
                let content = token_content(t).filter(|c| !c.is_empty()).ok_or_else(bad)?;
                added.push((content.to_string(), id));
            }
        }
        let special = |key: &str| -> Result<(String, u32)> {
            let v = cfg
                .get(key)
                .filter(|v| !v.is_null())
                .or_else(|| map.get(key).filter(|v| !v.is_null()))
                .ok_or_else(|| {
                    Error::format(format!("{shown}: no {key} (nor in {SPECIAL_TOKENS_FILE})"))
                })?;
            let content = token_content(v)
                .filter(|c| !c.is_empty())
                .ok_or_else(|| Error::format(format!("{shown}: {key} = {v}: not a token")))?;
            let id = added
                .iter()
                .find(|(c, _)| c == content)
                .map(|(_, i)| *i)
                .or_else(|| vocab.get(content).copied())
                .ok_or_else(|| {
                    Error::format(format!(
                        "{shown}: {key} {content:?} is neither an added token nor in {VOCAB_FILE}"
                    ))
                })?;
            Ok((content.to_string(), id))
        };
        let specials = [
            special("bos_token")?,
            special("eos_token")?,
            special("pad_token")?,
            special("unk_token")?,
        ];
        // transformers adds the special tokens to the added tokens, so the text is split on them too.
        for t in &specials {
            if !added.iter().any(|(c, _)| *c == t.0) {
                added.push(t.clone());
            }
        }
        added.sort_by(|a, b| b.0.len().cmp(&a.0.len()).then(a.0.cmp(&b.0)));
        Ok(Tokenizer {
            vocab,
            ranks,
            added,
            byte_enc: bytes_to_unicode(),
            bos: specials[0].1,
            eos: specials[1].1,
            pad: specials[2].1,
            unk: specials[3].1,
            max_len,
        })
    }

    /// Merge ranks from a `merges.txt` text: the first line (`#version: ...`) is skipped, as transformers
    /// does, then one `first second` pair per line, rank = line order; `shown` names the file in errors.
    pub fn parse_merges(text: &str, shown: &str) -> Result<HashMap<(String, String), usize>> {
        let mut ranks = HashMap::new();
        for (n, line) in text.trim().split('\n').enumerate().skip(1).take(MAX_MERGES) {
            let parts: Vec<&str> = line.split_whitespace().collect();
            let [a, b] = parts[..] else {
                return Err(Error::format(format!(
                    "{shown}: line {}: {line:?} is not a pair of symbols",
                    n + 1
                )));
            };
            // A repeated pair takes its later rank, as Python's dict(zip(merges, range(...))) gives.
            ranks.insert((a.to_string(), b.to_string()), n - 1);
        }
        Ok(ranks)
    }

    /// The sequence length every encoding is padded (and truncated) to (`model_max_length`).
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// Id of the begin-of-text token.
    pub fn bos_id(&self) -> u32 {
        self.bos
    }

    /// Id of the end-of-text token.
    pub fn eos_id(&self) -> u32 {
        self.eos
    }

    /// Id of the padding token.
    pub fn pad_id(&self) -> u32 {
        self.pad
    }

    /// BPE of one pre-token (already byte-encoded): the symbols, the last with `</w>`.
    pub fn bpe(&self, token: &str) -> Vec<String> {
        let mut word: Vec<String> = token.chars().map(String::from).collect();
        match word.last_mut() {
            Some(last) => last.push_str("</w>"),
            None => return Vec::new(),
        }
        while word.len() > 1 {
            let best = word
                .windows(2)
                .filter_map(|p| self.ranks.get(&(p[0].clone(), p[1].clone())))
                .min()
                .copied();
            let Some(rank) = best else { break };
            // Merge every occurrence of that pair, left to right (non-overlapping).
            let mut merged = Vec::with_capacity(word.len());
            let mut i = 0;
            while i < word.len() {
                if i + 1 < word.len()
                    && self.ranks.get(&(word[i].clone(), word[i + 1].clone())) == Some(&rank)
                {
                    merged.push(format!("{}{}", word[i], word[i + 1]));
                    i += 2;
                } else {
                    merged.push(std::mem::take(&mut word[i]));
                    i += 1;
                }
            }
            word = merged;
        }
        word
    }

    /// Token ids of `text` without bos/eos, padding or truncation.
    pub fn tokenize(&self, text: &str) -> Vec<u32> {
        let mut ids = Vec::new();
        let mut start = 0;
        let mut i = 0;
        while i < text.len() {
            let rest = &text[i..];
            if let Some((c, id)) = self
                .added
                .iter()
                .find(|(c, _)| rest.starts_with(c.as_str()))
            {
                self.tokenize_plain(&text[start..i], &mut ids);
                ids.push(*id);
                i += c.len();
                start = i;
            } else {
                i += rest.chars().next().map_or(1, char::len_utf8);
            }
        }
        self.tokenize_plain(&text[start..], &mut ids);
        ids
    }

    fn tokenize_plain(&self, text: &str, ids: &mut Vec<u32>) {
        let clean = basic_clean(text);
        for piece in pretokenize(&clean) {
            let enc: String = piece.bytes().map(|b| self.byte_enc[b as usize]).collect();
            for sym in self.bpe(&enc) {
                ids.push(self.vocab.get(&sym).copied().unwrap_or(self.unk));
            }
        }
    }

    /// The model input for `text`: `bos + tokens + eos`, tokens truncated to `max_len - 2`, padded with the
    /// pad id to exactly [`max_len`](Tokenizer::max_len) ids.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut toks = self.tokenize(text);
        toks.truncate(self.max_len - 2);
        let mut ids = Vec::with_capacity(self.max_len);
        ids.push(self.bos);
        ids.extend(toks);
        ids.push(self.eos);
        ids.resize(self.max_len, self.pad);
        ids
    }
}
