# Independent cross-check of the slider and pairwise analyses (analysis/sliders.py, preference.py,
# bradley_terry.py) against R, on the simulated exports of tests/analysis/test_protocol_statistics.py.
# Usage: Rscript tests/analysis/crosscheck_protocols.R sl.csv pw.csv fc.csv, where
#   python -m analysis simulate sl.csv --protocol sliders --participants 12 --pages 6 --per-page 3 \
#     --conditions N,A,B,C --effects 70,55,50,40 --references N --excluded 1 --seed 3
#   python -m analysis simulate pw.csv --protocol pairwise --participants 10 --repeats 2 --seed 4 --excluded 1
#   python -m analysis simulate fc.csv --protocol pairwise --participants 10 --repeats 2 --seed 5 --forced-choice
# (Debian bookworm: r-base-core 4.2.2, r-cran-bradleyterry2 1.1-2). Prints one line per number.
suppressPackageStartupMessages(library(BradleyTerry2))
args <- commandArgs(trailingOnly = TRUE)
say <- function(key, value) cat(sprintf("%s %.12g\n", key, value))
alpha <- 0.01

# sliders: per condition median CI (order statistics), mean CI; same-page Wilcoxon, Holm
s <- read.csv(args[1], stringsAsFactors = FALSE)
s <- s[s$excluded == "false", ]
conds <- c("N", "A", "B", "C")
for (c in conds) {
  x <- sort(s$rating[s$condition == c]); n <- length(x)
  k <- qbinom(1 - alpha / 2, n, 0.5)
  say(paste0("sl.", c, ".median_ci"), x[n - k]); say(paste0("sl.", c, ".median_ci_high"), x[k])
  say(paste0("sl.", c, ".mean_ci_half"), qt(1 - alpha / 2, n - 1) * sd(x) / sqrt(n))
}
page <- paste(s$participant_id, s$trial_index)
ps <- c(); vs <- c()
for (i in 1:3) for (j in (i + 1):4) {
  a <- s[s$condition == conds[i], ]; b <- s[s$condition == conds[j], ]
  m <- merge(data.frame(page = paste(a$participant_id, a$trial_index), ra = a$rating),
             data.frame(page = paste(b$participant_id, b$trial_index), rb = b$rating))
  w <- suppressWarnings(wilcox.test(m$ra, m$rb, paired = TRUE, exact = FALSE, correct = FALSE))
  say(paste0("sl.", conds[i], "-", conds[j], ".n_pairs"), nrow(m))
  vs <- c(vs, w$statistic); ps <- c(ps, w$p.value)
}
for (v in vs) say("sl.V", v)
for (p in ps) say("sl.p", p)
for (p in p.adjust(ps, "holm")) say("sl.p_holm", p)

# pairwise: wins / ties / losses per pair (a before b), binom.test, Holm, Wilson (prop.test, no correction)
pairwise_counts <- function(path) {
  d <- read.csv(path, stringsAsFactors = FALSE)
  d <- d[d$excluded == "false", ]
  conds <- c("N", "SA", "SB", "SC", "SD")
  out <- list()
  for (i in 1:4) for (j in (i + 1):5) {
    pref <- c(d$rating[d$condition == conds[i] & d$other_condition == conds[j]],
              -d$rating[d$condition == conds[j] & d$other_condition == conds[i]])
    out[[length(out) + 1]] <- c(i, j, sum(pref > 0), sum(pref == 0), sum(pref < 0))
  }
  do.call(rbind, out)
}
pc <- pairwise_counts(args[2])
ps <- c()
for (r in seq_len(nrow(pc))) {
  ps <- c(ps, binom.test(pc[r, 3], pc[r, 3] + pc[r, 5])$p.value)
  ci <- prop.test(pc[r, 3], sum(pc[r, 3:5]), correct = FALSE, conf.level = 0.95)$conf.int
  say("pw.win_ci_low", ci[1]); say("pw.win_ci_high", ci[2])
}
for (p in ps) say("pw.p", p)
for (p in p.adjust(ps, "holm")) say("pw.p_holm", p)

# Bradley-Terry on the forced-choice export (no ties): abilities relative to N
fc <- pairwise_counts(args[3])
conds <- c("N", "SA", "SB", "SC", "SD")
bt <- data.frame(p1 = factor(conds[fc[, 1]], levels = conds), p2 = factor(conds[fc[, 2]], levels = conds),
                 w1 = fc[, 3], w2 = fc[, 5])
fit <- BTm(cbind(w1, w2), p1, p2, data = bt, refcat = "N")
ab <- BTabilities(fit)
for (c in conds) say(paste0("bt.", c), ab[c, "ability"])
