# Independent cross-check of analysis/ against R, on the simulated exports of
# tests/analysis/test_analysis_crosscheck_r.py. Usage: Rscript tests/analysis/crosscheck.R ratings.csv [ordinal]
# The two CSVs: python -m analysis simulate cross.csv --seed 7 --excluded 1
#   python -c "from analysis.simulation.side_by_side import *; simulate_study(SimulationConfig(seed=3, n_participants=8,
#     n_trials=6, effects=(('Q1', (0.0, -1.0, -0.5)),))).to_csv('cross_ord.csv', index=False)"  (with `ordinal`)
# (Debian bookworm: r-base-core 4.2.2, r-cran-afex 1.2-1, r-cran-ordinal 2022.11-16). Prints one line per number.
suppressPackageStartupMessages({library(afex); library(ordinal)})
args <- commandArgs(trailingOnly = TRUE)
d <- read.csv(args[1], stringsAsFactors = FALSE)
d <- d[d$excluded == "false", ]
levels_c <- c("original", "predicted", "mismatched")
say <- function(key, value) cat(sprintf("%s %.12g\n", key, value))
for (q in unique(d$question)) {
  dq <- d[d$question == q, ]
  dq$condition <- factor(dq$condition, levels = levels_c)
  m <- aggregate(rating ~ participant_id + condition, dq, mean)
  a <- aov_ez("participant_id", "rating", m, within = "condition",
              anova_table = list(correction = "none", es = "ges"))
  s <- summary(a$Anova, multivariate = FALSE)
  t <- s$univariate.tests
  say(paste0(q, ".rm.F"), t["condition", "F value"])
  say(paste0(q, ".rm.p"), t["condition", "Pr(>F)"])
  say(paste0(q, ".rm.ges"), a$anova_table["condition", "ges"])
  say(paste0(q, ".rm.mauchly_W"), s$sphericity.tests["condition", "Test statistic"])
  say(paste0(q, ".rm.mauchly_p"), s$sphericity.tests["condition", "p-value"])
  say(paste0(q, ".rm.eps_gg"), s$pval.adjustments["condition", "GG eps"])
  say(paste0(q, ".rm.p_gg"), s$pval.adjustments["condition", "Pr(>F[GG])"])
  w <- reshape(m, idvar = "participant_id", timevar = "condition", direction = "wide")
  w <- as.matrix(w[, paste0("rating.", levels_c)])
  for (pair in list(c(1, 2), c(1, 3), c(2, 3))) {
    key <- paste0(q, ".", levels_c[pair[1]], "-", levels_c[pair[2]])
    tt <- t.test(w[, pair[1]], w[, pair[2]], paired = TRUE)
    say(paste0(key, ".t"), tt$statistic)
    say(paste0(key, ".p"), tt$p.value)
    wt <- suppressWarnings(wilcox.test(w[, pair[1]], w[, pair[2]], paired = TRUE, exact = FALSE, correct = FALSE))
    say(paste0(key, ".wilcoxon_p"), wt$p.value)
  }
  f <- friedman.test(w)
  say(paste0(q, ".friedman.chi2"), f$statistic)
  say(paste0(q, ".friedman.p"), f$p.value)
  b <- summary(aov(rating ~ condition, dq))[[1]]
  say(paste0(q, ".all_ratings.F"), b[1, "F value"])
  say(paste0(q, ".all_ratings.df2"), b[2, "Df"])
  # the paper's analysis: one-way ANOVA and pooled-SD Bonferroni t-tests on the participant x condition means
  pa <- summary(aov(rating ~ condition, m))[[1]]
  say(paste0(q, ".paper.F"), pa[1, "F value"])
  say(paste0(q, ".paper.df2"), pa[2, "Df"])
  say(paste0(q, ".paper.p"), pa[1, "Pr(>F)"])
  pt <- pairwise.t.test(m$rating, m$condition, p.adjust.method = "bonferroni")$p.value
  say(paste0(q, ".paper.p_bonf.original-predicted"), pt["predicted", "original"])
  say(paste0(q, ".paper.p_bonf.original-mismatched"), pt["mismatched", "original"])
  say(paste0(q, ".paper.p_bonf.predicted-mismatched"), pt["mismatched", "predicted"])
  if (length(args) > 1 && args[2] == "ordinal") {
    dq$r <- factor(dq$rating, ordered = TRUE)
    fit <- clm(r ~ condition + factor(participant_id) + factor(utterance_id), data = dq, link = "logit")
    co <- coef(summary(fit))
    say(paste0(q, ".ordinal.predicted"), co["conditionpredicted", "Estimate"])
    say(paste0(q, ".ordinal.mismatched"), co["conditionmismatched", "Estimate"])
    say(paste0(q, ".ordinal.se_predicted"), co["conditionpredicted", "Std. Error"])
  }
}
