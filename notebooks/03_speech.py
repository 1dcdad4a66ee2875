# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Speech: attention from prosody, and the narrated demonstration (Fig. 7, Table III, Eq. 2)
#
# **Question.** The teacher narrates each demonstration, "You take *THIS* and you put it
# *THERE*", stressing the words said at the grasp and at the drop. Two HMMs trained offline on
# pitch and energy of attentional bids ("Look here!") and neutral sentences score the last
# $W = 0.5$ s of voice at every 10 ms step; Eq. 2 gives the probability $p^S_j$ of an
# attentional utterance. Does $p^S$ light up at the stressed words and stay low elsewhere? How
# good are the pitch trackers the detector can use, and is the streaming detector exactly the
# forward procedure?
#
# **Data.** The demonstration of study 02 (same teacher seed), its narration composed by
# `cuebench.sim.teacher.voice.narrate` from the committed espeak-ng corpus (`data/raw/speech/`), the gaze saliency
# of `cuebench.models.cues.gaze` on the same clock; synthetic voiced signals of known f0 (`cuebench.sim.teacher.pitch_signals`);
# held-out utterances (other voices and phrases); real recorded speakers (Asterisk IVR prompts, codec2's example
# recordings, Czech and Dutch game dialog from Fish Fillets NG; `cuebench.sim.teacher.real_corpus`) with attentional
# twins made by Praat PSOLA resynthesis, evaluated on speakers outside a development split, leaving one speaker
# and one source out (`cuebench.sim.teacher.speech_eval`).
#
# **Model.** `cuebench.models.cues.prosody` (Praat pitch by Parselmouth, Sun's SHR in `cuebench.models.cues.shr`, Praat
# intensity, hmmlearn Baum-Welch, the streaming forward procedure), `cuebench.models.cues.gaze` (Eq. 1).

# %%
# needs: speech_detector speech_loso real_speech  (derived data in data/processed this study reads; the report builds it first)
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.cues import gaze, prosody
from cuebench.sim.teacher import detector, pitch_signals, real_corpus, speech_eval
from cuebench.sim.teacher.cues import DEFAULT_HALF_ANGLE
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.voice import listened_state, manifest, narrate
from cuebench.sim.workbench import plots, studies
from cuebench.sim.world.situations import TABLE_Z
from IPython.display import Markdown, display
from scipy.special import expit
from sklearn.metrics import roc_auc_score, roc_curve

studies.start("03_speech")
SEED = studies.seed(3, name="teacher")           # the demonstration of study 02
NARRATION_SEED = studies.seed(5, name="narration")
SYNTH_SEED = studies.seed(7, name="synthetic_signals")
NAMES = ("cylinder", "cube")

teacher = Teacher("expert", seed=SEED)
rec = teacher.demonstrate(teacher.situations(1)[0])
ev = rec.events
det = detector.default_detector()
audio, sr, segments = narrate(ev["this"], ev["there"], rec.t[-1], rng=np.random.default_rng(NARRATION_SEED),
                              return_segments=True)
# the robot has heard this teacher's neutral sentences before (as the teaching loop hears the narration)
t, pS, feats, obs = det.attention(audio, sr, return_features=True, running=listened_state(None, det.method))
origin, axes = gaze.table_plane(TABLE_Z)
objects = np.stack([rec.objects[k][0] for k in NAMES])
pG = gaze.saliency(rec.traces["head_position"], rec.traces["head_direction"], DEFAULT_HALF_ANGLE, origin, axes,
                   objects)
print(f"narration: {audio.size / sr:.2f} s at {sr} Hz, {len(t)} steps of 10 ms, {feats.voiced.mean():.0%} voiced; "
      f'"this" at {ev["this"]:.2f} s (grasp {ev["grasp"]:.2f} s), "there" at {ev["there"]:.2f} s '
      f"(release {ev['release']:.2f} s); default detector: pitch '{det.method}', normalisation '{det.norm}', "
      f"calibration a={det.calibration[0]:.4f}, b={det.calibration[1]:+.2f}, W = {det.window} s")

# %% [markdown]
# ## Fig. 7 for one narrated demonstration
#
# Rows: the sound signal (words placed by the narrator, stressed words in capitals), pitch on the
# voiced frames, energy, $p^S$ with the window $W$ (dashed, as in the paper) ending at the step
# where each stressed word is first detected ($p^S > 0.5$), and the gaze saliency $p^G$ of the
# cylinder (solid) and the cube (dashed); grasp and release as thin vertical lines.

# %%
words = {s["word"]: s for s in segments if s["stressed"]}


def detection(word, margin=0.5):
    """First step with p^S > 0.5 and how long p^S stays above 0.5, around a stressed word."""
    seg = words[word]
    sel = np.flatnonzero((t >= seg["start"] - margin) & (t <= seg["end"] + margin))
    above = sel[pS[sel] > 0.5]
    if above.size == 0:
        return None, 0.0, float(pS[sel].max())
    return int(above[0]), float(above.size * prosody.STEP), float(pS[sel].max())


(j_this, hold_this, max_this), (j_there, hold_there, max_there) = detection("this"), detection("there")
fig, axs = plt.subplots(5, 1, figsize=(11, 11), sharex=True,
                        gridspec_kw=dict(height_ratios=[1.2, 1, 1, 1, 1]))
ta = np.arange(audio.size) / sr
axs[0].plot(ta, audio, lw=0.3, color="k")
for s in segments:
    word = s["word"].upper() if s["stressed"] else s["word"]
    axs[0].text((s["start"] + s["end"]) / 2, 0.92, word, transform=axs[0].get_xaxis_transform(), ha="center",
                fontsize=9, fontweight="bold" if s["stressed"] else "normal")
axs[0].set_ylabel("signal (a.u.)")
axs[0].set_title('"You take THIS and you put it THERE": speech (rows 1-4) and gaze (row 5) priors')
f0 = np.where(feats.voiced, feats.f0, np.nan)
axs[1].plot(t, f0, ".", ms=2.5, color="C0")
axs[1].set_ylabel("pitch $f_0$ (Hz)")
axs[2].plot(t, feats.energy, lw=0.9, color="C1")
axs[2].set_ylabel("energy (dB)")
axs[3].plot(t, pS, lw=1.2, color="C3")
axs[3].set_ylim(-0.05, 1.05)
axs[3].set_ylabel("$p^S$ (Eq. 2)")
plots.plot_saliency(axs[4], rec.t, pG, NAMES, ylabel="$p^G$ (Eq. 1)")
axs[4].legend(loc="center right", fontsize=8)
axs[4].set_xlabel("t (s)")
for a in axs[:4]:
    for j in (j_this, j_there):   # the window in which each bid is first detected (p^S > 0.5)
        if j is not None:
            plots.mark_window(a, t[j], det.window)
for a in axs[1:]:
    plots.mark_events(a, ev, names=("grasp", "release"), label=a is axs[4])
axs[4].legend(loc="center right", fontsize=8)
fig.tight_layout()
studies.savefig(fig, "fig7_speech_gaze")
plt.show()

# %%
far = np.min(np.abs(t[:, None] - np.array([ev["this"], ev["there"]])[None]), axis=1) > 0.75
delay = {w: (t[j] - words[w]["start"]) if j is not None else np.nan for w, j in (("this", j_this), ("there", j_there))}
for w, mx, hold in (("THIS", max_this, hold_this), ("THERE", max_there, hold_there)):
    print(f"{w}: max p^S {mx:.3f}; first above 0.5 {1e3 * delay[w.lower()]:+.0f} ms after the word starts "
          f"(word {1e3 * (words[w.lower()]['end'] - words[w.lower()]['start']):.0f} ms long), above 0.5 for {hold:.2f} s")
print(f"farther than 0.75 s from both words: mean p^S {pS[far].mean():.3f}, "
      f"{np.mean(pS[far] > 0.5):.1%} of the steps above 0.5")
# Eq. 3's joint spotlight on this one demonstration, on the gaze clock
pS_on_gaze = np.interp(rec.t, t, pS)
joint = pG * pS_on_gaze[:, None]
after = rec.t > ev["release"]
print(f"joint spotlight p^G p^S: cylinder max {joint[rec.t <= ev['grasp'], 0].max():.2f} up to the grasp, "
      f"cube max {joint[(rec.t > ev['grasp']) & ~after, 1].max():.2f} between grasp and release; after the release "
      f"the cylinder's p^G reaches {pG[after, 0].max():.2f} but its joint spotlight only {joint[after, 0].max():.2f}")
studies.headline("pS_max_this", max_this, ".3f", description='max p^S within 0.5 s of the stressed "THIS"')
studies.headline("pS_max_there", max_there, ".3f", description='max p^S within 0.5 s of the stressed "THERE"')
studies.headline("pS_hold_this", hold_this, ".2f", unit="s", description='time p^S stays above 0.5 around "THIS"')
studies.headline("pS_mean_elsewhere", pS[far].mean(), ".3f",
                 description="mean p^S farther than 0.75 s from both stressed words (false alarms)");

# %% [markdown]
# Because $p^S$ scores the last $W$ seconds, it is a held signal rather than an instantaneous one:
# it stays up after a stressed word has ended. The onsets printed above place it relative to the
# words (a negative onset means the detector already fires on the words leading up to the
# stressed one).

# %% [markdown]
# ## Pitch trackers compared on signals of known f0
#
# Praat autocorrelation (`ac`, the project's default), Praat subharmonic summation (`shs`) and
# Sun's subharmonic-to-harmonic ratio (`shr`, the paper's choice, implemented in `cuebench.models.cues.shr`),
# on 1.5 s signals whose f0 follows a speech-like contour: a harmonic series and glottal pulses
# through formants, around 110 and 220 Hz, at 20, 10 and 0 dB SNR. Gross error: more than 20 %
# off, over frames called voiced; recall: frames called voiced (the signals are voiced throughout).

# %%
g = np.random.default_rng(SYNTH_SEED)
ts = np.arange(int(1.5 * pitch_signals.SR)) / pitch_signals.SR
rows, examples = [], {}
for gen in (pitch_signals.harmonic, pitch_signals.glottal):
    for base in (110.0, 220.0):
        for snr in (20.0, 10.0, 0.0):
            f0_true = pitch_signals.contour(ts, base)
            x = gen(f0_true, snr, g)
            for method in prosody.METHODS:
                te, fe = prosody.pitch(x, pitch_signals.SR, method)
                gpe, recall = pitch_signals.gross_error(te, fe, ts, f0_true)
                rows.append({"signal": gen.__name__, "f0 (Hz)": int(base), "SNR (dB)": int(snr), "method": method,
                             "gross error": gpe, "voicing recall": recall})
                if gen is pitch_signals.glottal and base == 110.0 and snr == 10.0:
                    examples[method] = (te, fe)
synth = pd.DataFrame(rows)
wide = synth.pivot_table(index=["signal", "f0 (Hz)", "SNR (dB)"], columns="method",
                         values=["gross error", "voicing recall"])
display(wide.style.format("{:.3f}"))
summary = synth.groupby("method")[["gross error", "voicing recall"]].agg(["mean", "max"])
display(summary.style.format("{:.3f}"))

# %%
fig, axs = plt.subplots(1, 2, figsize=(13, 4.2))
f0_true = pitch_signals.contour(ts, 110.0)
axs[0].plot(ts, f0_true, color="k", lw=2, label="true f0")
for k, (method, (te, fe)) in enumerate(examples.items()):
    axs[0].plot(te, np.where(fe > 0, fe, np.nan), ".", ms=3, color=f"C{k}", label=method)
axs[0].set_xlabel("t (s)")
axs[0].set_ylabel("f0 (Hz)")
axs[0].set_title("Glottal pulses around 110 Hz, 10 dB SNR")
axs[0].legend(fontsize=9)
cond = synth.assign(case=synth["signal"] + " " + synth["f0 (Hz)"].map("{:.0f} Hz".format) + " "
                    + synth["SNR (dB)"].map("{:.0f} dB".format))
cases = cond["case"].unique()
w = 0.27
for k, method in enumerate(prosody.METHODS):
    v = cond[cond["method"] == method].set_index("case").loc[cases]
    axs[1].bar(np.arange(len(cases)) + (k - 1) * w, 100 * v["gross error"], w, color=f"C{k}", label=method)
    axs[1].plot(np.arange(len(cases)) + (k - 1) * w, 100 * (1 - v["voicing recall"]), "v", color=f"C{k}", ms=5)
axs[1].axhline(2, color="0.4", ls="--", lw=0.8, label="2% goal (gross error)")
axs[1].set_xticks(np.arange(len(cases)), cases, rotation=45, ha="right", fontsize=8)
axs[1].plot([], [], "v", color="0.3", label="missed voiced frames")
axs[1].set_ylabel("% of frames")
axs[1].set_title("Gross error (bars) and missed voiced frames (triangles)")
axs[1].legend(fontsize=8)
fig.tight_layout()
plt.show()
for method in prosody.METHODS:
    sub = synth[(synth["method"] == method) & (synth["SNR (dB)"] > 0)]
    studies.headline(f"gpe_max_{method}", sub["gross error"].max(), ".2%",
                     description=f"worst gross pitch error of '{method}' on synthetic voiced signals at 10-20 dB SNR")
studies.headline("gpe_max_0dB", synth[synth["SNR (dB)"] == 0]["gross error"].max(), ".2%",
                 description="worst gross pitch error of any method at 0 dB SNR");

# %% [markdown]
# ### The three trackers on the narration
#
# On real (synthesized) speech there is no ground truth; we compare the trackers with each other:
# the fraction of frames each calls voiced, and, on frames two trackers both call voiced, how
# often they agree within 20 %.

# %%
tracks = {m: prosody.pitch(audio, sr, m)[1] for m in prosody.METHODS}
tp = prosody.pitch(audio, sr, "ac")[0]
agree = pd.DataFrame(index=prosody.METHODS, columns=prosody.METHODS, dtype=float)
for m1 in prosody.METHODS:
    for m2 in prosody.METHODS:
        both = (tracks[m1] > 0) & (tracks[m2] > 0)
        agree.loc[m1, m2] = np.mean(np.abs(tracks[m1][both] - tracks[m2][both]) <= 0.2 * tracks[m2][both])
voicing = pd.Series({m: np.mean(tracks[m] > 0) for m in prosody.METHODS}, name="voiced fraction")
display(voicing.to_frame().T.style.format("{:.2f}"))
display(agree.style.format("{:.3f}").set_caption("agreement within 20 % on frames both call voiced"))

fig, ax = plt.subplots(figsize=(11, 3.4))
for k, m in enumerate(prosody.METHODS):
    ax.plot(tp, np.where(tracks[m] > 0, tracks[m], np.nan), ".", ms=3, color=f"C{k}", label=m)
plots.mark_events(ax, ev, names=("this", "there"))
ax.set_xlabel("t (s)")
ax.set_yscale("log")
ax.set_ylabel("f0 (Hz, log scale)")
ax.set_title("Pitch of the narration by the three trackers")
ax.legend(fontsize=8, ncol=5)
fig.tight_layout()
plt.show()
studies.headline("narration_ac_shr_agreement", agree.loc["shr", "ac"], ".3f",
                 description="fraction of narration frames voiced for both where SHR is within 20% of Praat AC");

# %% [markdown]
# ## Attentional vs neutral on held-out espeak utterances (paper structure)
#
# Detectors of the paper's structure (per-utterance normalisation, Eq. 2) are trained on the espeak
# corpus's training utterances, attentional bids and neutral instruction-like sentences (Table III);
# the held-out utterances are other phrases by other voices. The score of a whole
# utterance is $\log L^A - \log L^N$ (forward procedure); the AUC is that of this score as a
# classifier. We train a detector for the paper's SHR pitch as well as Praat AC. (The default
# detector is trained on real voices too; it is evaluated on them below.)

# %%
held = [u for u in manifest()["utterances"] if u["split"] == "heldout"]
labels = np.array([u["label"] == "attentional" for u in held])
corpus = studies.data_path("raw", "speech")
detectors = {m: prosody.train_detector(corpus / "train" / "attentional", corpus / "train" / "neutral", method=m)
             for m in ("ac", "shr")}
auc, roc = {}, {}
for method, d in detectors.items():
    feats_h = prosody.wav_features([corpus / u["file"] for u in held], method)
    scores = np.array([d.score(f) for f in feats_h])
    auc[method] = roc_auc_score(labels, scores)
    roc[method] = roc_curve(labels, scores)
train = [u for u in manifest()["utterances"] if u["split"] == "train"]
print(f"training: {sum(u['label'] == 'attentional' for u in train)} attentional and "
      f"{sum(u['label'] == 'neutral' for u in train)} neutral utterances, voices {sorted({u['voice'] for u in train})}")
print(f"held-out: {len(held)} utterances ({labels.sum()} attentional), voices "
      f"{sorted({u['voice'] for u in held})}")
fig, ax = plt.subplots(figsize=(4.8, 4.5))
for k, (method, (fpr, tpr, _)) in enumerate(roc.items()):
    ax.plot(fpr, tpr, color=f"C{k}", drawstyle="steps-post", label=f"{method}: AUC {auc[method]:.3f}")
ax.plot([0, 1], [0, 1], color="0.6", ls=":")
ax.set_xlabel("false positive rate (neutral called attentional)")
ax.set_ylabel("true positive rate")
ax.set_title("Held-out utterances")
ax.legend(loc="lower right")
fig.tight_layout()
plt.show()
for method in detectors:
    studies.headline(f"heldout_auc_{method}", auc[method], ".3f",
                     description=f"attentional vs neutral AUC on held-out voices and phrases, pitch '{method}'")

# %% [markdown]
# ## Real voices it never heard
#
# The corpus: recorded speakers from Debian packages (`cuebench.sim.teacher.real_corpus`): Asterisk IVR prompts
# (telephone band, read), codec2's test recordings (telephone band and radio; one at 16 kHz) and the acted Czech
# and Dutch dialog of the game Fish Fillets NG (22.05 kHz), at most eight utterances per speaker. Every recorded
# utterance gives a neutral version (identity PSOLA resynthesis) and an attentional twin (pitch +2..+8 st, range
# x1.3-2.5 around the speaker's median, 5-25 % slower, +3..+9 dB). The table lists each speaker with how its
# labels were obtained; a sex "estimated" comes from the median f0, not from the package.
#
# The development speakers (one per source) make every design choice (the pitch tracker, by the pooled AUC over
# their utterances: within each of them all three trackers separate the classes perfectly); the numbers below
# are on the other, **held-out** speakers only, in two leave-outs: one speaker at a time (training on all the
# others), and one source at a time (training on the other sources and the espeak voices). A tested speaker's
# first two utterances are its enrolment and are never tested. Rows:
#
# - **baseline**: the paper's structure (per-utterance normalisation, Eq. 2, Praat AC);
# - **utterance+cal**: the same HMMs, window log-likelihood ratio calibrated (Platt, fitted on the other
#   held-out speakers' out-of-fold windows);
# - **speaker+cal**: HMMs on speaker z-scores, the enrolment as the tested speaker's reference, calibrated;
# - **running+cal**: the same HMMs without an enrolment, the speaker's baseline estimated causally from
#   everything heard so far, the two enrolment utterances first (the default detector,
#   `data/processed/speech_detector.npz`, is these HMMs trained on every speaker, with the tracker named below;
#   the teaching loop hears so).
#
# Utterance score: the 90th percentile of the frames' $p^S$; **decision**: the utterance's own probability of
# being a bid (Platt fit of the 90th-percentile window LLR on the other speakers' utterances). Frame numbers:
# neutral voiced windows with $p^S > 0.5$ (false alarms) and attentional ones (hits; a whole-utterance bid is a
# stressed event over its whole length). Intervals: 95 %, bootstrap over held-out speakers.

# %%
real = real_corpus.manifest()
spk_rows = {}
for f in real["files"]:
    r = spk_rows.setdefault(f["speaker"], {"source": f["source_set"], "languages": set(), "sex": f["sex"],
                                           "rate (Hz)": f["source_rate"], "split": f["split"], "utterances": 0,
                                           "speaker label": f["speaker_source"], "sex label": f["sex_source"]})
    r["languages"].add(f["language"])
    r["utterances"] += f["label"] == "neutral"
speakers_df = pd.DataFrame(spk_rows).T.assign(languages=lambda d: d["languages"].map(lambda v: ", ".join(sorted(v))))
display(speakers_df)
print(f"{len(speakers_df)} speakers, languages {sorted({f['language'] for f in real['files']})}, "
      f"sexes {speakers_df['sex'].value_counts().to_dict()}, splits {speakers_df['split'].value_counts().to_dict()}")

# %%
loso = speech_eval.loso_results()
held = loso["heldout"]
DETS = ("baseline", "utterance+cal", "speaker+cal", "running+cal")
dev_auc = pd.DataFrame(loso["development_auc"]).T
display(dev_auc.style.format("{:.3f}").set_caption("development speakers: AUC of the enrolled detector per tracker "
                                                   f"(chosen: {loso['tracker']})"))
same_tracker = loso["tracker"] == detector.METHOD
print(f"development choice of tracker: {loso['tracker']}; the default detector uses '{detector.METHOD}' "
      + ("(the same; its calibration a={:.4f}, b={:+.2f} {} the Platt fit on this run's out-of-fold running windows)"
         .format(*det.calibration, "equals" if np.allclose(det.calibration, loso["default_calibration"]) else
                 "differs from") if same_tracker else
         "(not the same: the numbers below are the development choice's, not the default detector's; see "
         "cuebench.sim.teacher.detector.METHOD for why)"))


def pooled_table(block, dets, key="rows", ikey="intervals"):
    """Pooled numbers of the named detectors with their speaker-bootstrap intervals."""
    out = {}
    for d in dets:
        p, iv = loso[block][d][key]["pooled"], loso[block][d][ikey]
        spk = [loso[block][d][key][s]["auc"] for s in held]
        out[d] = {"AUC": f"{p['auc']:.3f} [{iv['auc'][0]:.3f}, {iv['auc'][1]:.3f}]",
                  "worst speaker AUC": f"{min(spk):.3f}",
                  "frame FA": f"{p['frame_false_alarms']:.1%} [{iv['frame_false_alarms'][0]:.1%}, "
                              f"{iv['frame_false_alarms'][1]:.1%}]",
                  "frame hits": f"{p['frame_hits']:.0%} [{iv['frame_hits'][0]:.0%}, {iv['frame_hits'][1]:.0%}]",
                  "event hits": f"{p['event_hits']:.0%}",
                  "utterance hits / FA": f"{p['hits']:.0%} / {p['false_alarms']:.0%}",
                  "n": p["n_attentional"] + p["n_neutral"]}
    return pd.DataFrame(out).T


display(pooled_table("loso", DETS).style.set_caption(f"leave one speaker out, {len(held)} held-out speakers, "
                                                     "90th-percentile score"))
display(pooled_table("loso", DETS, "rows_decision", "intervals_decision").style.set_caption(
    "leave one speaker out, decision score"))
display(pooled_table("losource", ("speaker+cal", "running+cal")).style.set_caption(
    "leave one source out (sources " + ", ".join(sorted(set(loso["sources"].values()))) + "), 90th-percentile score"))
per_spk = pd.DataFrame({f"{blk}: {d}": {s: loso[blk][d]["rows"][s]["auc"] for s in held}
                        for blk, dets in (("loso", DETS), ("losource", ("speaker+cal", "running+cal"))) for d in dets})
display(per_spk.style.format("{:.3f}").set_caption("AUC per held-out speaker"))
fa_spk = pd.DataFrame({f"{blk}: {d}": {s: loso[blk][d]["rows"][s]["frame_false_alarms"] for s in held}
                       for blk, dets in (("loso", DETS), ("losource", ("speaker+cal", "running+cal"))) for d in dets})
display(fa_spk.style.format("{:.1%}").set_caption("neutral frames above 0.5 per held-out speaker"))
enrol_s = np.array(list(loso["enrol_seconds"].values()))
print(f"the running detector hears {enrol_s.min():.1f}-{enrol_s.max():.1f} s (median {np.median(enrol_s):.1f} s) of "
      "each held-out speaker's neutral speech (its two enrolment utterances) before the first test utterance")

# %% [markdown]
# ### The distribution over held-out speakers
#
# Each dot is one held-out speaker (colour: its source); the bars are the pooled value with its speaker-bootstrap
# interval. Left: utterance AUC; right: the fraction of neutral voiced windows above 0.5.

# %%
cols = ["loso: baseline", "loso: speaker+cal", "loso: running+cal", "losource: speaker+cal", "losource: running+cal"]
src_colour = {s: f"C{k}" for k, s in enumerate(sorted(set(loso["sources"].values())))}
fig, axs = plt.subplots(1, 2, figsize=(13, 4.6))
jit = np.random.default_rng(0).uniform(-0.15, 0.15, len(held))
for ax, table_, name, ikey, scale in ((axs[0], per_spk, "auc", "auc", 1), (axs[1], fa_spk, "frame_false_alarms",
                                                                         "frame_false_alarms", 100)):
    for j, c in enumerate(cols):
        blk, d = c.split(": ")
        ax.scatter(j + jit, scale * table_.loc[held, c], c=[src_colour[loso["sources"][s]] for s in held], s=22,
                   zorder=3)
        p, iv = loso[blk][d]["rows"]["pooled"][name], loso[blk][d]["intervals"][ikey]
        ax.errorbar(j + 0.3, scale * p, yerr=[[scale * (p - iv[0])], [scale * (iv[1] - p)]], fmt="s", color="k",
                    capsize=4, ms=5)
    ax.set_xticks(range(len(cols)), [c.replace(": ", "\n") for c in cols], fontsize=8)
for s, c in src_colour.items():
    axs[0].scatter([], [], c=c, label=s)
axs[0].axhline(loso["goals"]["min_speaker_auc"], color="0.5", ls=":", lw=1, label="goal: no speaker below")
axs[0].axhline(loso["goals"]["auc_enrolled"], color="0.5", ls="--", lw=1, label="goal: AUC enrolled")
axs[0].set_ylabel("utterance AUC")
axs[0].set_title("AUC per held-out speaker (pooled: black, 95 % interval)")
axs[0].legend(fontsize=7, loc="lower left")
axs[1].axhline(100 * loso["goals"]["frame_false_alarms"], color="0.5", ls="--", lw=1, label="goal")
axs[1].set_ylabel("% of neutral voiced windows above 0.5")
axs[1].set_title("Frame false alarms per held-out speaker")
axs[1].legend(fontsize=7)
fig.tight_layout()
studies.savefig(fig, "speech_speakers")
plt.show()

# %% [markdown]
# ### Reliability of $p^S$ on held-out speakers
#
# Voiced windows of the held-out speakers' test utterances (leave one speaker out), pooled; a window's class is its
# utterance's. Perfect calibration lies on the diagonal; the expected calibration error (ECE) is the
# count-weighted mean distance from it.

# %%
fig, ax = plt.subplots(1, 2, figsize=(11, 4.4))
for k, d in enumerate(DETS):
    rel = loso["loso"][d]["reliability"]
    mp, fr, n = (np.array(rel[x], dtype=float) for x in ("mean_p", "frequency", "count"))
    ok = n > 0
    ax[0].plot(mp[ok], fr[ok], "o-", color=f"C{k}", label=f"{d} (ECE {rel['ece']:.3f})")
    ax[1].bar(np.arange(n.size) + (k - 1.5) * 0.2, n / n.sum(), 0.2, color=f"C{k}", label=d)
ax[0].plot([0, 1], [0, 1], color="0.6", ls=":")
ax[0].set_xlabel("predicted $p^S$ (bin mean)")
ax[0].set_ylabel("fraction of windows from attentional utterances")
ax[0].set_title("Reliability, held-out speakers")
ax[0].legend(fontsize=8)
ax[1].set_xticks(np.arange(n.size), [f"{e:.1f}" for e in np.linspace(0, 0.9, n.size)], fontsize=8)
ax[1].set_xlabel("bin of $p^S$ (lower edge)")
ax[1].set_ylabel("fraction of windows")
ax[1].set_title("Where the windows' $p^S$ falls")
ax[1].legend(fontsize=8)
fig.tight_layout()
studies.savefig(fig, "speech_reliability")
plt.show()

# %% [markdown]
# ### The goals on held-out speakers
#
# Pooled utterance AUC (90th-percentile score) >= 0.95 enrolled and >= 0.9 without enrolment; neutral frames
# above 0.5 <= 5 %; no held-out speaker below AUC 0.85. Each goal in both leave-outs; the gap is how far the
# measured value is from the goal (positive: reached with that margin).

# %%
goals = loso["goals"]


def goal_table():
    """Every goal against the held-out numbers of both leave-outs."""
    out = []
    for blk, blk_name in (("loso", "leave one speaker out"), ("losource", "leave one source out")):
        for d, kind in (("speaker+cal", "enrolled"), ("running+cal", "without enrolment")):
            r = loso[blk][d]["rows"]
            spk = {s: r[s]["auc"] for s in held}
            worst = min(spk, key=spk.get)
            auc_goal = goals["auc_enrolled"] if kind == "enrolled" else goals["auc_running"]
            for goal, value, target, higher in (
                    (f"pooled AUC {kind} >= {auc_goal}", r["pooled"]["auc"], auc_goal, True),
                    (f"neutral frames above 0.5 <= {goals['frame_false_alarms']:.0%}", r["pooled"]["frame_false_alarms"],
                     goals["frame_false_alarms"], False),
                    (f"no speaker below {goals['min_speaker_auc']} (worst: {worst})", spk[worst],
                     goals["min_speaker_auc"], True)):
                gap = value - target if higher else target - value
                out.append({"leave-out": blk_name, "detector": d, "goal": goal, "value": value, "reached": gap >= 0,
                            "gap": gap})
    return pd.DataFrame(out)


goal_df = goal_table()
display(goal_df.style.format({"value": "{:.3f}", "gap": "{:+.3f}"}))
for blk in ("loso", "losource"):
    for d in ("speaker+cal", "running+cal"):
        tag = f"{blk}_{d.replace('+', '_')}"
        r = loso[blk][d]["rows"]
        studies.headline(f"{tag}_auc", r["pooled"]["auc"], ".3f",
                         description=f"pooled utterance AUC on held-out real speakers, {blk}, {d}")
        studies.headline(f"{tag}_frame_fa", r["pooled"]["frame_false_alarms"], ".1%",
                         description=f"neutral voiced windows above 0.5, held-out speakers, {blk}, {d}")
        studies.headline(f"{tag}_worst_auc", min(r[s]["auc"] for s in held), ".3f",
                         description=f"worst held-out speaker's AUC, {blk}, {d}")
studies.headline("loso_baseline_auc", loso["loso"]["baseline"]["rows"]["pooled"]["auc"], ".3f",
                 description="pooled utterance AUC on held-out real speakers, paper-structure baseline");

# %% [markdown]
# ## The streaming detector is the forward procedure
#
# The streaming detector updates $\log L^A_j, \log L^N_j$ of the window incrementally (block
# prefix and suffix products). Here it is fed the narration's frames in chunks of 10 frames
# (100 ms, what a sound card delivers) and compared with hmmlearn's `score` of both HMMs on the
# voiced frames of every window, recomputed from scratch at each step.

# %%
B = int(round(det.window / prosody.STEP))
ma, mn = det.to_hmmlearn(0), det.to_hmmlearn(1)
voiced = feats.voiced
t0 = time.perf_counter()
ref = np.full((len(obs), 2), np.nan)
for j in range(len(obs)):
    w = slice(max(0, j - B + 1), j + 1)
    o = obs[w][voiced[w]]
    if len(o):
        ref[j] = ma.score(o), mn.score(o)
t_hmmlearn = time.perf_counter() - t0
t0 = time.perf_counter()
stream = det.stream()
got = np.concatenate([stream.push_observations(obs[i:i + 10], voiced[i:i + 10], return_loglik=True)[1]
                      for i in range(0, len(obs), 10)])
t_stream = time.perf_counter() - t0
ok = ~np.isnan(ref[:, 0])
diff = np.abs(got[ok] - ref[ok]).max()
p_ref = expit(ref[ok, 0] - ref[ok, 1])
p_diff = np.abs(expit(got[ok, 0] - got[ok, 1]) - p_ref).max()
print(f"{ok.sum()} windows with voice: max |log-likelihood difference| {diff:.1e}, max |p^S difference| {p_diff:.1e}")
print(f"this run: streaming {1e3 * t_stream:.1f} ms, hmmlearn per window {1e3 * t_hmmlearn:.0f} ms "
      f"(timings vary with the machine's load; see the benchmarks page)")
assert diff < 1e-9
studies.headline("stream_vs_hmmlearn", diff, ".1e",
                 description="max |log L| difference, streaming forward vs hmmlearn score per window (narration)");

# %% [markdown]
# ## Conclusion

# %%
best_auc = max(auc, key=auc.get)


def loso_text():
    """The held-out conclusion, from the numbers against the goals."""
    def fmt(blk, d):
        r, iv = loso[blk][d]["rows"], loso[blk][d]["intervals"]
        worst = min(held, key=lambda s: r[s]["auc"])
        return (f"AUC {r['pooled']['auc']:.3f} [{iv['auc'][0]:.3f}, {iv['auc'][1]:.3f}], worst speaker {worst} "
                f"{r[worst]['auc']:.3f}, neutral frames above 0.5 {r['pooled']['frame_false_alarms']:.1%} "
                f"[{iv['frame_false_alarms'][0]:.1%}, {iv['frame_false_alarms'][1]:.1%}], attentional frames above "
                f"0.5 {r['pooled']['frame_hits']:.0%}")

    n_src = len(set(loso["sources"].values()))
    out = (f"- Real voices: {len(speakers_df)} recorded speakers; design choices on {len(loso['development'])} "
           f"development speakers (tracker: {loso['tracker']}), numbers on the {len(held)} held-out ones "
           f"(95 % intervals, bootstrap over speakers).\n")
    for blk, name in (("loso", "leave one speaker out"), ("losource", f"leave one source out ({n_src} sources)")):
        out += f"- {name.capitalize()}: " + "; ".join(f"**{d}** {fmt(blk, d)}" for d in ("speaker+cal", "running+cal"))
        out += ".\n"
    b0 = loso["loso"]["baseline"]["rows"]["pooled"]
    out += (f"- Paper-structure baseline, leave one speaker out: AUC {b0['auc']:.3f}, neutral frames above 0.5 "
            f"{b0['frame_false_alarms']:.1%}.\n")
    missed = goal_df[~goal_df["reached"]]
    out += ("- Goals: " + ("all reached" if missed.empty else
                           f"{len(goal_df) - len(missed)} of {len(goal_df)} reached; missed: " + "; ".join(
                               f"{r['detector']} ({r['leave-out']}) {r['goal']}: {r['value']:.3f}, short by "
                               f"{-r['gap']:.3f}" for _, r in missed.iterrows())) + ".\n")
    out += (f"- Without enrolment the detector has heard a median {np.median(enrol_s):.1f} s of the speaker's neutral "
            "speech before the first test utterance, less than the goal's 10 s.\n")
    return out


pS_h, pG_h = "<i>p</i><sup>S</sup>", "<i>p</i><sup>G</sup>"
back = pG[after, 0].max()
after_text = (f"After the release the cylinder's {pG_h} reaches {back:.2f} (the gaze goes back to its initial place, "
              f"the error the paper remarks on in Fig. 7), but by then {pS_h} has fallen, so the cylinder's joint "
              f"spotlight after the release stays at or below {joint[after, 0].max():.2f}." if back > 0.5 else
              f"After the release the cylinder's {pG_h} stays at or below {back:.2f} and its joint spotlight at or "
              f"below {joint[after, 0].max():.2f}.")
display(Markdown(
    f"- The narration's stressed words light the detector up: max {pS_h} {max_this:.2f} near THIS and "
    f"{max_there:.2f} near THERE, first above 0.5 {1e3 * delay['this']:+.0f} and {1e3 * delay['there']:+.0f} ms "
    f"after the words start, for {hold_this:.2f} and {hold_there:.2f} s; farther than 0.75 s from them the mean "
    f"{pS_h} is {pS[far].mean():.3f}.\n"
    f"- Eq. 3's joint spotlight {pG_h}{pS_h} on this demonstration: cylinder up to "
    f"{joint[rec.t <= ev['grasp'], 0].max():.2f} before the grasp, cube up to "
    f"{joint[(rec.t > ev['grasp']) & ~after, 1].max():.2f} before the release. {after_text}\n"
    f"- Pitch: on synthetic voices at 10-20 dB SNR the worst gross errors are "
    + ", ".join(f"{m} {synth[(synth['method'] == m) & (synth['SNR (dB)'] > 0)]['gross error'].max():.1%}"
                for m in prosody.METHODS)
    + f" (at 0 dB up to {synth[synth['SNR (dB)'] == 0]['gross error'].max():.1%}); mean voicing recall "
    + ", ".join(f"{m} {synth[synth['method'] == m]['voicing recall'].mean():.2f}" for m in prosody.METHODS)
    + f". On the narration SHR agrees with Praat AC on {agree.loc['shr', 'ac']:.1%} of the frames both call voiced.\n"
    f"- Held-out espeak AUC (paper structure): " + ", ".join(f"{m} {a:.3f}" for m, a in auc.items())
    + f" (best: {best_auc}).\n" + loso_text() +
    f"- The streaming detector equals hmmlearn's forward procedure on every window to {diff:.0e}."))

# %%
studies.verdict(
    question="Does the speech prior p^S (Eq. 2) light up at the stressed words and stay low elsewhere?",
    sentence=(f"Max p^S is {max_this:.2f} near THIS and {max_there:.2f} near THERE, mean {pS[far].mean():.3f} "
              f"farther than 0.75 s from them. On {len(held)} real speakers it never heard (one held out at a time), "
              f"the speaker-normalised detector without enrolment (tracker {loso['tracker']}) reaches AUC "
              f"{loso['loso']['running+cal']['rows']['pooled']['auc']:.3f} "
              f"with {loso['loso']['running+cal']['rows']['pooled']['frame_false_alarms']:.0%} of neutral frames above "
              f"0.5 (enrolled {loso['loso']['speaker+cal']['rows']['pooled']['auc']:.3f}; paper-structure baseline "
              f"{loso['loso']['baseline']['rows']['pooled']['auc']:.3f}); {int(goal_df['reached'].sum())} of "
              f"{len(goal_df)} goal checks reached."),
    key_figure="fig7_speech_gaze",
    key_numbers=["pS_max_this", "loso_running_cal_auc", "loso_running_cal_frame_fa", "loso_speaker_cal_auc"])
