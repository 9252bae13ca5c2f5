//! The CLIP tokenizer and text encoder of the canonicalisation pipeline against the original code's run
//! (`golden/canon_tiny`: transformers 4.42 `CLIPTokenizer` without ftfy and `CLIPTextModel`), the encoder on
//! the GPU with validation on. Token ids must match exactly; embeddings are checked by relative L2,
//! `||got - want|| / ||want||` over the whole tensor, plus NaN/inf checks. A hand-written vocabulary with
//! real merges checks the BPE itself (the golden vocabulary has none), and damaged folders are refused by
//! name.

mod support;

use safetensors::tensor::{Dtype, TensorView};
use std::path::{Path, PathBuf};
use stdgen::nn::diffusion::clip_text::POSITION_IDS_KEY;
use stdgen::nn::diffusion::tokenizer::{basic_clean, bytes_to_unicode, pretokenize};
use stdgen::nn::diffusion::{ClipText, Tokenizer};
use stdgen::nn::trace::Trace;
use support::gpu::with_gpu;
use support::{golden_path, Golden};

/// The prompt of the canonicalisation pipeline (config.json `pipeline_call.prompt`).
const PROMPT: &str = "high quality, best quality";

/// Bound on `text_embeddings_cfg` (relative L2): the issue asks for 1e-4; f32 in torch's order otherwise,
/// measured 2.2e-7 on lavapipe. A 1e-2 change of one fc2 bias gives 1.3e-3 (the refusal test).
const TEXT_REL: f64 = 5e-6;

fn rel_l2(got: &[f32], want: &[f32], what: &str) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(g.is_finite(), "{what}: got[{i}] = {g}");
        assert!(w.is_finite(), "{what}: want[{i}] = {w}");
        num += (g as f64 - w as f64).powi(2);
        den += (w as f64).powi(2);
    }
    (num / den).sqrt()
}

fn case_dir(sub: &str) -> PathBuf {
    PathBuf::from(golden_path(&format!("canon_tiny/{sub}")))
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-clip-text-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn tokenizer_gives_the_golden_ids() {
    let tok = Tokenizer::load(&case_dir("tokenizer")).unwrap();
    let g = Golden::open("canon_tiny/case.safetensors");
    assert_eq!(tok.max_len(), 77);
    for (text, key) in [
        ("", "text_input_ids_uncond"),
        (PROMPT, "text_input_ids_cond"),
    ] {
        let want: Vec<u32> = g.i64(key).iter().map(|&v| v as u32).collect();
        assert_eq!(g.shape(key), vec![1, 77], "{key}");
        assert_eq!(tok.encode(text), want, "{text:?} ({key})");
    }
}

/// Writes a tokenizer folder: `vocab` (token, id), merges after the version line, pad/unk tokens.
fn write_tokenizer(dir: &Path, vocab: &[(&str, u32)], merges: &[&str], pad: &str, max_len: u32) {
    let v: serde_json::Map<String, serde_json::Value> = vocab
        .iter()
        .map(|(k, i)| (k.to_string(), serde_json::json!(i)))
        .collect();
    std::fs::write(dir.join("vocab.json"), serde_json::to_string(&v).unwrap()).unwrap();
    let m = format!("#version: 0.2\n{}\n", merges.join("\n"));
    std::fs::write(dir.join("merges.txt"), m).unwrap();
    let cfg = serde_json::json!({
        "bos_token": {"content": "<|startoftext|>"},
        "eos_token": "<|endoftext|>",
        "pad_token": pad,
        "unk_token": "<|endoftext|>",
        "model_max_length": max_len,
        "tokenizer_class": "CLIPTokenizer",
    });
    std::fs::write(dir.join("tokenizer_config.json"), cfg.to_string()).unwrap();
}

/// A small vocabulary with merges, built like CLIP's: byte symbols, their `</w>` forms, then merged symbols.
/// The expected ids follow the BPE by hand (the lowest-rank pair merges first, every occurrence).
#[test]
fn tokenizer_applies_bpe_merges_in_rank_order() {
    let dir = tmp_dir("bpe");
    let vocab = [
        ("!", 0),
        ("l", 1),
        ("o", 2),
        ("w", 3),
        ("e", 4),
        ("r", 5),
        ("w</w>", 6),
        ("r</w>", 7),
        ("o</w>", 8),
        ("lo", 9),
        ("low</w>", 10),
        ("er</w>", 11),
        ("low", 12),
        ("lower</w>", 13),
        ("s</w>", 14),
        ("'s</w>", 15),
        ("t", 16),
        ("i", 17),
        ("it</w>", 18),
        ("1</w>", 19),
        ("2</w>", 20),
        (",</w>", 21),
        ("<|startoftext|>", 30),
        ("<|endoftext|>", 31),
    ];
    // Ranks: "l o" first, so "lower" is l o w e r</w> -> lo w e r</w> -> (e r</w>) lo w er</w> -> (lo w)
    // low er</w> -> (low er</w>) lower</w>.
    let merges = [
        "l o",
        "e r</w>",
        "lo w</w>",
        "lo w",
        "low er</w>",
        "' s</w>",
        "i t</w>",
    ];
    write_tokenizer(&dir, &vocab, &merges, "!", 12);
    let tok = Tokenizer::load(&dir).unwrap();
    assert_eq!((tok.bos_id(), tok.eos_id(), tok.pad_id()), (30, 31, 0));
    assert_eq!(tok.bpe("lower"), vec!["lower</w>"]);
    assert_eq!(tok.tokenize("lower"), vec![13]);
    assert_eq!(tok.tokenize("low"), vec![10]);
    // Case and whitespace are normalised; "it's" splits into "it" + "'s"; digits are one token each;
    // "lowo" has no merge for (low, o</w>): low + o</w>.
    assert_eq!(
        tok.tokenize("  LOW\tIt's\n12, lowo"),
        vec![10, 18, 15, 19, 20, 21, 12, 8]
    );
    // "!" is the pad token, so an added token: split out before BPE, mapped to its own id.
    assert_eq!(tok.tokenize("low!low"), vec![10, 0, 10]);
    // A symbol with no id takes the unk id (<|endoftext|>).
    assert_eq!(tok.tokenize("q"), vec![31]);
    // bos + tokens + eos, padded to model_max_length ...
    assert_eq!(
        tok.encode("lower low"),
        vec![30, 13, 10, 31, 0, 0, 0, 0, 0, 0, 0, 0]
    );
    // ... and truncated to it with the eos kept.
    let long = tok.encode("low low low low low low low low low low low");
    assert_eq!(long.len(), 12);
    assert_eq!(long[0], 30);
    assert_eq!(long[11], 31);
    assert!(long[1..11].iter().all(|&i| i == 10), "{long:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn tokenizer_pieces_follow_the_clip_pattern() {
    assert_eq!(
        pretokenize("it's a cat's 3rd-place!! <|endoftext|> we'll"),
        vec![
            "it",
            "'s",
            "a",
            "cat",
            "'s",
            "3",
            "rd",
            "-",
            "place",
            "!!",
            "<|endoftext|>",
            "we",
            "'ll"
        ]
    );
    assert_eq!(pretokenize("déjà 2x ✓"), vec!["déjà", "2", "x", "✓"]);
    // A literal's length must not cut a multi-byte character.
    assert_eq!(pretokenize("'中'é"), vec!["'", "中", "'", "é"]);
    assert_eq!(basic_clean("  High\u{200b} QUALITY\t\n"), "high quality");
    assert_eq!(basic_clean("a中b"), "a 中 b");
    // GPT-2's byte map: printable bytes map to themselves, space to U+0120, NUL to U+0100.
    let m = bytes_to_unicode();
    assert_eq!((m[b'a' as usize], m[b' ' as usize], m[0]), ('a', 'Ġ', 'Ā'));
    let mut all: Vec<char> = m.to_vec();
    all.sort();
    all.dedup();
    assert_eq!(all.len(), 256, "bytes_to_unicode is one-to-one");
}

#[test]
fn tokenizer_refuses_damaged_folders_by_name() {
    let src = case_dir("tokenizer");
    let copy = |name: &str| {
        let d = tmp_dir(name);
        for f in [
            "vocab.json",
            "merges.txt",
            "tokenizer_config.json",
            "special_tokens_map.json",
        ] {
            std::fs::copy(src.join(f), d.join(f)).unwrap();
        }
        d
    };
    let refuse = |d: &Path, needle: &str| {
        let e = Tokenizer::load(d).unwrap_err().to_string();
        assert!(
            e.contains(needle),
            "{}: {e} should name {needle}",
            d.display()
        );
        let _ = std::fs::remove_dir_all(d);
    };
    let d = copy("no-merges");
    std::fs::remove_file(d.join("merges.txt")).unwrap();
    refuse(&d, "merges.txt");
    let d = copy("bad-merges");
    std::fs::write(d.join("merges.txt"), "#version: 0.2\na b\nc d e\n").unwrap();
    refuse(&d, "line 3");
    let d = copy("bad-vocab");
    std::fs::write(d.join("vocab.json"), "[1, 2]").unwrap();
    refuse(&d, "vocab.json");
    let d = copy("no-max-len");
    let cfg = std::fs::read_to_string(d.join("tokenizer_config.json")).unwrap();
    std::fs::write(
        d.join("tokenizer_config.json"),
        cfg.replace("\"model_max_length\": 77", "\"model_max_length\": \"long\""),
    )
    .unwrap();
    refuse(&d, "model_max_length");
    let d = copy("unknown-pad");
    let cfg = std::fs::read_to_string(d.join("tokenizer_config.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&cfg).unwrap();
    v["pad_token"] = serde_json::json!("<pad>");
    std::fs::write(d.join("tokenizer_config.json"), v.to_string()).unwrap();
    refuse(&d, "pad_token \"<pad>\"");
    assert!(Tokenizer::load(Path::new("/nonexistent/tokenizer")).is_err());
}

#[test]
fn text_encoder_matches_golden_text_embeddings() {
    with_gpu(|gpu| {
        let g = Golden::open("canon_tiny/case.safetensors");
        let enc = ClipText::load(gpu, &case_dir("text_encoder")).unwrap();
        let want = g.f32("text_embeddings_cfg");
        assert_eq!(g.shape("text_embeddings_cfg"), vec![2, 77, 24]);
        let mut ids = g.i64("text_input_ids_uncond");
        ids.extend(g.i64("text_input_ids_cond"));
        let mut tr = Trace::default();
        let got = enc.forward(&ids, 2, Some(&mut tr)).unwrap();
        let r = rel_l2(&got, &want, "text_embeddings_cfg");
        eprintln!("text_embeddings_cfg from the golden ids: rel L2 {r:e}");
        assert!(r <= TEXT_REL, "rel L2 {r:e} > {TEXT_REL:e}");
        let last = tr.get("clip_text_last_hidden_state").unwrap();
        assert_eq!(last.shape, vec![2, 77, 24]);
        assert_eq!(last.data, got, "returned and traced states differ");
        assert!(tr.get("clip_text_layer1_out").is_some());
        // Through the tokenizer and u32 ids: the same ids, so the same numbers bit for bit.
        let tok = Tokenizer::load(&case_dir("tokenizer")).unwrap();
        let via = enc.encode_prompts(&tok, &["", PROMPT]).unwrap();
        assert_eq!(
            via, got,
            "encode_prompts differs from forward on the golden ids"
        );
        // Each row on its own gives the same numbers as in the batch.
        let one = enc.forward(&ids[77..], 1, None).unwrap();
        assert_eq!(one, got[77 * 24..], "batched and single rows differ");
    });
}

/// A copy of the text encoder folder with the config edited by `cfg` and the tensors by `tensors`.
fn damaged_encoder(
    name: &str,
    cfg: impl Fn(&mut serde_json::Value),
    tensors: impl Fn(&mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>),
) -> PathBuf {
    let src = case_dir("text_encoder");
    let d = tmp_dir(name);
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("config.json")).unwrap()).unwrap();
    cfg(&mut c);
    std::fs::write(d.join("config.json"), c.to_string()).unwrap();
    let bytes = std::fs::read(src.join("model.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut list: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.dtype(), t.shape().to_vec(), t.data().to_vec()))
        .collect();
    tensors(&mut list);
    let views: Vec<(String, TensorView)> = list
        .iter()
        .map(|(n, dt, s, b)| (n.clone(), TensorView::new(*dt, s.clone(), b).unwrap()))
        .collect();
    std::fs::write(
        d.join("model.safetensors"),
        safetensors::serialize(views, None).unwrap(),
    )
    .unwrap();
    d
}

fn position_ids(n: usize) -> (String, Dtype, Vec<usize>, Vec<u8>) {
    let b: Vec<u8> = (0..n as i64).flat_map(i64::to_le_bytes).collect();
    (POSITION_IDS_KEY.to_string(), Dtype::I64, vec![1, n], b)
}

#[test]
fn text_encoder_refuses_bad_configs_weights_and_ids_by_name() {
    with_gpu(|gpu| {
        let refuse = |d: &Path, needle: &str| {
            let e = match ClipText::load(gpu, d) {
                Ok(_) => panic!("{}: loaded", d.display()),
                Err(e) => e.to_string(),
            };
            assert!(
                e.contains(needle),
                "{}: {e} should name {needle}",
                d.display()
            );
            let _ = std::fs::remove_dir_all(d);
        };
        let d = damaged_encoder(
            "vision",
            |c| c["model_type"] = "clip_vision_model".into(),
            |_| {},
        );
        refuse(&d, "model_type");
        let d = damaged_encoder("act", |c| c["hidden_act"] = "relu".into(), |_| {});
        refuse(&d, "hidden_act");
        let d = damaged_encoder("heads", |c| c["num_attention_heads"] = 5.into(), |_| {});
        refuse(&d, "num_attention_heads");
        let d = damaged_encoder("layers", |c| c["num_hidden_layers"] = 3.into(), |_| {});
        refuse(&d, "missing text_model.encoder.layers.2.");
        let d = damaged_encoder(
            "missing",
            |_| {},
            |l| l.retain(|t| t.0 != "text_model.final_layer_norm.bias"),
        );
        refuse(&d, "missing text_model.final_layer_norm.bias");
        let d = damaged_encoder(
            "extra",
            |_| {},
            |l| {
                let mut t = l[0].clone();
                t.0 = "text_model.extra.weight".into();
                l.push(t);
            },
        );
        refuse(&d, "unexpected text_model.extra.weight");
        let d = damaged_encoder("bad-pos-ids", |_| {}, |l| l.push(position_ids(76)));
        refuse(&d, POSITION_IDS_KEY);
        // The position-id buffer with its real shape is accepted and changes nothing.
        let d = damaged_encoder("pos-ids", |_| {}, |l| l.push(position_ids(77)));
        let enc = ClipText::load(gpu, &d).unwrap();
        let g = Golden::open("canon_tiny/case.safetensors");
        let ids = g.i64("text_input_ids_cond");
        let want = g.f32("text_embeddings_cfg");
        let got = enc.forward(&ids, 1, None).unwrap();
        assert!(rel_l2(&got, &want[77 * 24..], "with position_ids") <= TEXT_REL);
        let _ = std::fs::remove_dir_all(&d);
        // A 1e-2 change of one bias is visible far above the bound (the test can fail).
        let d = damaged_encoder(
            "bias",
            |_| {},
            |l| {
                let t = l
                    .iter_mut()
                    .find(|t| t.0 == "text_model.encoder.layers.1.mlp.fc2.bias")
                    .unwrap();
                let v = f32::from_le_bytes(t.3[0..4].try_into().unwrap()) + 1e-2;
                t.3[0..4].copy_from_slice(&v.to_le_bytes());
            },
        );
        let moved = ClipText::load(gpu, &d)
            .unwrap()
            .forward(&ids, 1, None)
            .unwrap();
        let r = rel_l2(&moved, &want[77 * 24..], "one bias moved");
        eprintln!("one fc2 bias + 1e-2: rel L2 {r:e}");
        assert!(r > 20.0 * TEXT_REL, "rel L2 {r:e}");
        let _ = std::fs::remove_dir_all(&d);
        // mv_tiny's text encoder (quick_gelu, one layer, vocabulary 16) loads with its own layout.
        let mv = ClipText::load(gpu, Path::new(&golden_path("mv_tiny/text_encoder"))).unwrap();
        assert_eq!(mv.config().act, stdgen::kernels::Act::QuickGelu);
        let few: Vec<u32> = (0..16).collect();
        let x = mv.forward(&few, 2, None).unwrap();
        assert!(x.len() == 16 * 8 && x.iter().all(|v| v.is_finite()));
        // Bad ids and lengths.
        let mut bad = ids.clone();
        bad[5] = 514;
        let e = enc_err(enc.forward(&bad, 1, None));
        assert!(
            e.contains("token id 514") && e.contains("position 5"),
            "{e}"
        );
        bad[5] = -1;
        assert!(enc_err(enc.forward(&bad, 1, None)).contains("token id -1"));
        assert!(enc_err(enc.forward(&ids, 2, None)).contains("77 ids for 2"));
        let long = vec![0u32; 78];
        assert!(enc_err(enc.forward(&long, 1, None)).contains("1..=77"));
        assert!(enc_err(enc.forward::<u32>(&[], 1, None)).contains("0 ids"));
        assert!(enc_err(
            enc.encode_prompts(&Tokenizer::load(&case_dir("tokenizer")).unwrap(), &[])
        )
        .contains("no prompts"));
    });
}

fn enc_err(r: stdgen::Result<Vec<f32>>) -> String {
    match r {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}
