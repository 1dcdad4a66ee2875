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
# held-out utterances (other voices and phrases); real recorded speakers (Asterisk IVR prompts in five languages,
# codec2's example recordings; `cuebench.sim.teacher.real_corpus`) with attentional twins made by Praat PSOLA
# resynthesis, evaluated leave-one-speaker-out (`cuebench.sim.teacher.speech_eval`).
#
# **Model.** `cuebench.models.cues.prosody` (Praat pitch by Parselmouth, Sun's SHR in `cuebench.models.cues.shr`, Praat
# intensity, hmmlearn Baum-Welch, the streaming forward procedure), `cuebench.models.cues.gaze` (Eq. 1).

# %%
# needs: speech_detector speech_loso  (derived data in data/processed this study reads; the report builds it first)
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from cuebench.models.cues import gaze, prosody
from cuebench.sim.teacher import detector, pitch_signals, speech_eval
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
# ## Real voices, leave one speaker out
#
# Six recorded speakers are held out in turn (Allison in English and Spanish, June in French, Carlo in
# Italian, the Russian IVR voice, two codec2 radio recordings); the detectors train on the other five,
# six short codec2 clips and the espeak voices. Every recorded utterance gives a neutral version
# (identity PSOLA resynthesis) and an attentional twin (pitch +2..+8 st, range x1.3-2.5 around the
# speaker's median, 5-25 % slower, +3..+9 dB). The held-out speaker's first two utterances are an
# enrolment and are never tested. Rows:
#
# - **baseline**: the paper's structure (per-utterance normalisation, Eq. 2, Praat AC);
# - **utterance+cal**: the same HMMs, window log-likelihood ratio calibrated (Platt, fitted on the
#   other speakers' out-of-fold windows);
# - **speaker+cal** (the improved detector): HMMs on speaker z-scores, the enrolment as the held-out
#   speaker's reference, calibrated, the pitch tracker chosen per fold on the other speakers;
# - **running+cal**: the same HMMs without an enrolment, the speaker's baseline estimated causally from
#   everything heard so far (the default detector, `data/processed/speech_detector.npz`, is these HMMs
#   trained on every speaker and calibrated this way; the teaching loop's narration is heard so).
#
# Utterance score: the 90th percentile of the frames' $p^S$ (as a user reading `--csv` would); hits and false
# alarms at 0.5; frame false alarms: neutral voiced windows with $p^S > 0.5$. A second score, the mean
# $p^S$ over voiced windows, is shown beside it: it was added after the first run showed the 90th
# percentile of calibrated windows firing on neutral speech, so it was not chosen blind. A third, **decision**,
# is the utterance's own probability of being a bid: a Platt fit of the 90th-percentile window LLR on the
# *other* speakers' out-of-fold utterances, so its 0.5 threshold is tuned without the held-out speaker
# (added, like the mean, after seeing the false alarms of the first two).

# %%
loso = speech_eval.loso_results()
DETS = ("baseline", "utterance+cal", "speaker+cal", "running+cal")
SCORES = (("q90", "rows"), ("mean", "rows_mean"), ("decision", "rows_decision"))
rows = []
for d in DETS:
    for stat, key in SCORES:
        for spk, r in loso["detectors"][d][key].items():
            rows.append({"detector": d, "score": stat, "speaker": spk, "AUC": r["auc"], "hits": r["hits"],
                         "false alarms": r["false_alarms"], "frame FA": r["frame_false_alarms"],
                         "n": r["n_attentional"] + r["n_neutral"]})
table = pd.DataFrame(rows)
wide_loso = table.pivot_table(index=["detector", "score"], columns="speaker", values="AUC", sort=False)
display(wide_loso.style.format("{:.3f}").set_caption("AUC per held-out speaker and pooled"))
pooled = table[table["speaker"] == "pooled"].set_index(["detector", "score"])[["AUC", "hits", "false alarms",
                                                                               "frame FA", "n"]]
display(pooled.style.format({"AUC": "{:.3f}", "hits": "{:.0%}", "false alarms": "{:.0%}", "frame FA": "{:.0%}"})
        .set_caption("pooled over the held-out speakers' test utterances"))
per_speaker_rates = table[table["speaker"] != "pooled"].pivot_table(
    index=["detector", "score"], columns="speaker", values="false alarms", sort=False)
display(per_speaker_rates.style.format("{:.0%}").set_caption("false alarms (neutral utterances above 0.5) per speaker"))
trackers = pd.DataFrame({m: {f"{v} pooled AUC": r["q90"]["auc"] for v, r in res.items()}
                         for m, res in loso["per_method_pooled"].items()}).T
display(trackers.style.format("{:.3f}").set_caption("pitch trackers, all folds (the choice per fold used only the "
                                                    "other speakers)"))
choice_counts = pd.Series(loso["tracker_choice"]).value_counts()
print("tracker chosen per held-out speaker (on the other speakers):", loso["tracker_choice"])
print(f"most often chosen: {choice_counts.index[0]} ({choice_counts.iloc[0]} of {choice_counts.sum()} folds); "
      f"the default detector (data/processed/speech_detector.npz) uses '{detector.METHOD}'")
cal = pd.DataFrame({d: {s: f"a={c[0]:.4f}, b={c[1]:+.2f}" for s, c in loso["detectors"][d]["calibration"].items()}
                    for d in DETS[1:]})
display(cal.style.set_caption("Platt calibration fitted for each held-out speaker (on the others)"))

# %% [markdown]
# ### Reliability of $p^S$ on held-out speakers
#
# Voiced windows of the held-out speakers' test utterances, pooled; a window's class is its
# utterance's. Perfect calibration lies on the diagonal; the expected calibration error (ECE) is the
# count-weighted mean distance from it.

# %%
fig, ax = plt.subplots(1, 2, figsize=(11, 4.4))
for k, d in enumerate(DETS):
    rel = loso["detectors"][d]["reliability"]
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
goals = loso["goals"]


def goal_check(d, key):
    rws = loso["detectors"][d][key]
    spk = {s: r["auc"] for s, r in rws.items() if s != "pooled"}
    p = rws["pooled"]
    return {"pooled AUC": (p["auc"], p["auc"] >= goals["pooled_auc"]),
            "worst speaker AUC": (min(spk.values()), min(spk.values()) >= goals["min_speaker_auc"]),
            "false alarms": (p["false_alarms"], p["false_alarms"] <= goals["false_alarms"]),
            "hits": (p["hits"], p["hits"] >= goals["hits"]), "worst speaker": min(spk, key=spk.get)}


checks = {(d, k): goal_check(d, k) for d in DETS for _, k in SCORES}
for d in DETS:
    for stat, k in SCORES:
        p = loso["detectors"][d][k]["pooled"]
        studies.headline(f"loso_auc_{d.replace('+', '_')}_{stat}", p["auc"], ".3f",
                         description=f"pooled leave-one-speaker-out AUC on real voices, {d}, utterance score {stat}")
        studies.headline(f"loso_fa_{d.replace('+', '_')}_{stat}", p["false_alarms"], ".0%",
                         description=f"false alarms (neutral utterances above 0.5), {d}, utterance score {stat}")
studies.headline("loso_ece_speaker_cal", loso["detectors"]["speaker+cal"]["reliability"]["ece"], ".3f",
                 description="expected calibration error of p^S on held-out speakers, improved detector (enrolment)")
studies.headline("loso_ece_running_cal", loso["detectors"]["running+cal"]["reliability"]["ece"], ".3f",
                 description="expected calibration error of p^S on held-out speakers, default detector (running)");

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
    """The leave-one-speaker-out conclusion, from the numbers against the goals."""
    def fmt(c):
        return (f"pooled AUC {c['pooled AUC'][0]:.3f}, worst speaker {c['worst speaker']} "
                f"{c['worst speaker AUC'][0]:.3f}, hits {c['hits'][0]:.0%}, false alarms {c['false alarms'][0]:.0%}")

    def missed(c):
        names = [k for k in ("pooled AUC", "worst speaker AUC", "false alarms", "hits") if not c[k][1]]
        return "meets every goal" if not names else "misses: " + ", ".join(names)

    out = (f"- Real voices, leave one speaker out ({len(loso['speakers'])} speakers; goals: pooled AUC >= "
           f"{goals['pooled_auc']}, no speaker below {goals['min_speaker_auc']}, false alarms <= "
           f"{goals['false_alarms']:.0%}, hits >= {goals['hits']:.0%}). With the 90th-percentile utterance score: ")
    out += "; ".join(f"**{d}** {fmt(checks[(d, 'rows')])} ({missed(checks[(d, 'rows')])})" for d in DETS) + ".\n"
    out += ("- With the mean over voiced windows (chosen after seeing the first run): "
            + "; ".join(f"**{d}** {fmt(checks[(d, 'rows_mean')])} ({missed(checks[(d, 'rows_mean')])})"
                        for d in DETS) + ".\n")
    out += ("- With the utterance decision calibrated on the other speakers (chosen after seeing the first run): "
            + "; ".join(f"**{d}** {fmt(checks[(d, 'rows_decision')])} ({missed(checks[(d, 'rows_decision')])})"
                        for d in DETS) + ".\n")
    c = checks[("running+cal", "rows_decision")]
    gaps = [f"{k} {c[k][0]:.3f} vs goal {goal}" for k, goal in
            (("pooled AUC", goals["pooled_auc"]), ("worst speaker AUC", goals["min_speaker_auc"]),
             ("false alarms", goals["false_alarms"]), ("hits", goals["hits"])) if not c[k][1]]
    out += ("- The default detector (running+cal) with the utterance decision: "
            + ("every goal met" if not gaps else "gap: " + "; ".join(gaps)) + ".\n")
    fixed = loso["per_method_pooled"]
    out += ("- For reference, one tracker in every fold (a choice that would use the test speakers, so not the "
            "result): pooled AUC of speaker+cal with the 90th-percentile score "
            + ", ".join(f"{m} {fixed[m]['speaker+cal']['q90']['auc']:.3f}" for m in fixed)
            + "; false alarms " + ", ".join(f"{m} {fixed[m]['speaker+cal']['q90']['false_alarms']:.0%}"
                                            for m in fixed)
            + ". Within each speaker the improved detectors separate the classes almost perfectly; pooled over "
              "speakers, whose scores come from different calibrations (and trackers), they separate less.\n")
    eces = {d: loso["detectors"][d]["reliability"]["ece"] for d in DETS}
    out += ("- Calibration on held-out speakers: expected calibration error "
            + ", ".join(f"{d} {e:.3f}" for d, e in eces.items()) + ". Pitch tracker chosen per fold: "
            + ", ".join(f"{s} {m}" for s, m in loso["tracker_choice"].items()) + ".\n")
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
              f"farther than 0.75 s from them. Real voices, one speaker held out at a time: the default detector "
              f"reaches pooled AUC {checks[('running+cal', 'rows_decision')]['pooled AUC'][0]:.3f}, hits "
              f"{checks[('running+cal', 'rows_decision')]['hits'][0]:.0%}, false alarms "
              f"{checks[('running+cal', 'rows_decision')]['false alarms'][0]:.0%} (paper-structure baseline "
              f"{checks[('baseline', 'rows')]['pooled AUC'][0]:.3f}, "
              f"{checks[('baseline', 'rows')]['hits'][0]:.0%}, {checks[('baseline', 'rows')]['false alarms'][0]:.0%})."),
    key_figure="fig7_speech_gaze",
    key_numbers=["pS_max_this", "loso_auc_running_cal_decision", "loso_fa_running_cal_decision",
                 "loso_auc_baseline_q90"])
