# Reference values for tests/analysis/test_r_reference.py, computed with R (afex, car, psych).
#
# Run from this folder:  Rscript make_reference.R   (writes reference.json beside the designs)
# R 4.2 with Debian's r-cran-afex, r-cran-car, r-cran-psych and r-cran-jsonlite is enough.
#
# Each design is a long CSV (subject, group, condition, scale, item, value; blank value =
# unanswered, blank group = unknown). The steps mirror the app's analysis so that the numbers
# can be compared one for one:
#   * a scale score is the mean of the answered items of a subject in a condition, missing when
#     fewer than half of the scale's items were answered;
#   * descriptives use every available score;
#   * the tests use complete cases: subjects with a score in every condition and, where the
#     design has a between factor, a known group (blank group -> left out of every test);
#   * rm ANOVA: afex::aov_ez(within = condition); mixed ANOVA: afex::aov_ez(between = group,
#     within = condition) with type = 3 (afex sets sum-to-zero contrasts) and type = 2;
#     Greenhouse-Geisser and Huynh-Feldt epsilons and Mauchly's test from car's summary;
#   * pairwise: t.test(paired = TRUE), wilcox.test(paired = TRUE) (exact when there are no ties
#     or zeros); Friedman: friedman.test; alpha: psych::alpha on complete rows.
suppressPackageStartupMessages({
  library(afex)
  library(car)
  library(psych)
  library(jsonlite)
})
options(warn = 1)

score_table <- function(d) {
  k <- tapply(d$item, d$scale, function(x) length(unique(x)))
  keys <- unique(d[, c("subject", "group", "condition", "scale")])
  keys$score <- NA_real_
  for (i in seq_len(nrow(keys))) {
    rows <- d$subject == keys$subject[i] & d$condition == keys$condition[i] & d$scale == keys$scale[i]
    answered <- d$value[rows][!is.na(d$value[rows])]
    if (length(answered) >= 0.5 * k[[keys$scale[i]]]) keys$score[i] <- mean(answered)
  }
  keys
}

complete_cases <- function(scores, conditions, has_group) {
  ok <- tapply(!is.na(scores$score), scores$subject, sum) == length(conditions)
  keep <- names(ok)[ok]
  if (has_group) keep <- intersect(keep, unique(scores$subject[scores$group != ""]))
  out <- scores[scores$subject %in% keep, ]
  out$subject <- factor(out$subject)
  out$condition <- factor(out$condition, levels = conditions)
  out
}

number_or_null <- function(x) if (length(x) == 0 || is.null(x)) NA else unname(x)

afex_tables <- function(data, between, type) {
  args <- list(id = "subject", dv = "score", data = data, within = "condition", type = type)
  if (!is.null(between)) args$between <- between
  fit <- suppressMessages(do.call(aov_ez, args))
  uni <- suppressWarnings(summary(fit$Anova, multivariate = FALSE))
  tests <- uni$univariate.tests
  adjust <- uni$pval.adjustments
  sphericity <- uni$sphericity.tests
  ges <- suppressMessages(anova(fit, es = "ges", correction = "none"))
  effects <- list()
  for (term in setdiff(rownames(tests), "(Intercept)")) {
    entry <- list(
      SS = tests[term, "Sum Sq"], df1 = tests[term, "num Df"],
      error_SS = tests[term, "Error SS"], df2 = tests[term, "den Df"],
      F = tests[term, "F value"], p = tests[term, "Pr(>F)"],
      ges = ges[term, "ges"]
    )
    # car leaves the corrections NA (and their p values 0) when the error SSP matrix is singular
    # or the factor has two levels: only finite epsilons are written.
    if (!is.null(adjust) && term %in% rownames(adjust) && !is.na(adjust[term, "GG eps"])) {
      entry$eps_gg <- adjust[term, "GG eps"]
      entry$p_gg <- adjust[term, "Pr(>F[GG])"]
      entry$eps_hf <- adjust[term, "HF eps"]
      entry$p_hf <- adjust[term, "Pr(>F[HF])"]
    }
    if (!is.null(sphericity) && term %in% rownames(sphericity)) {
      entry$mauchly_W <- sphericity[term, "Test statistic"]
      entry$mauchly_p <- sphericity[term, "p-value"]
    }
    name <- if (term == "condition") "within" else if (term == "group") "between" else "interaction"
    effects[[name]] <- entry
  }
  effects
}

# Base R's own sphericity corrections (stats::anova.mlm, test = "Spherical"): unlike car, it gives
# the Greenhouse-Geisser epsilon also when the error SSP matrix is singular (n <= k - 1).
spherical_test <- function(data) {
  wide <- reshape(data[, c("subject", "condition", "score")], idvar = "subject", timevar = "condition",
                  direction = "wide")
  fit <- lm(as.matrix(wide[, -1]) ~ 1)
  table <- anova(fit, X = ~1, test = "Spherical")
  # anova.mlm prints its epsilon rounded; the same Box epsilon from the contrasts' error covariance:
  contrasts <- contr.poly(ncol(wide) - 1)  # orthonormal, orthogonal to the constant
  lambda <- eigen(cov(as.matrix(wide[, -1]) %*% contrasts), symmetric = TRUE, only.values = TRUE)$values
  list(F = table[1, "F"], df1 = table[1, "num Df"], df2 = table[1, "den Df"], p = table[1, "Pr(>F)"],
       eps_gg = sum(lambda)^2 / (length(lambda) * sum(lambda^2)), p_gg = table[1, "G-G Pr"],
       p_hf = table[1, "H-F Pr"])
}

safely <- function(expr) tryCatch(expr, error = function(e) list(error = conditionMessage(e)))

pairwise_tests <- function(data, conditions) {
  wide <- reshape(data[, c("subject", "condition", "score")], idvar = "subject", timevar = "condition",
                  direction = "wide")
  out <- list()
  for (i in seq_along(conditions)) for (j in seq_along(conditions)) if (i < j) {
    a <- wide[[paste0("score.", conditions[i])]]
    b <- wide[[paste0("score.", conditions[j])]]
    d <- a - b
    # t.test stops on constant differences ("data are essentially constant"): no t there.
    t <- tryCatch(suppressWarnings(t.test(a, b, paired = TRUE)), error = function(e) NULL)
    exact <- all(d != 0) && !any(duplicated(abs(d)))
    w <- if (any(d != 0)) suppressWarnings(wilcox.test(a, b, paired = TRUE, exact = exact)) else NULL
    out[[length(out) + 1]] <- list(
      a = conditions[i], b = conditions[j], n = length(d), mean_diff = mean(d),
      t = if (is.null(t)) NA else unname(t$statistic), dof = if (is.null(t)) NA else unname(t$parameter),
      p = if (is.null(t)) NA else t$p.value,
      ci_low = if (is.null(t)) NA else t$conf.int[1], ci_high = if (is.null(t)) NA else t$conf.int[2],
      wilcoxon_V = if (is.null(w)) NA else unname(w$statistic),
      wilcoxon_p = if (is.null(w)) NA else w$p.value, wilcoxon_exact = exact
    )
  }
  out
}

alpha_of <- function(d, scale_name, condition = NULL) {
  rows <- d[d$scale == scale_name & (is.null(condition) | d$condition %in% condition), ]
  wide <- reshape(rows[, c("subject", "condition", "item", "value")], idvar = c("subject", "condition"),
                  timevar = "item", direction = "wide")
  items <- na.omit(wide[, grep("^value\\.", names(wide)), drop = FALSE])
  if (ncol(items) < 2) return(NULL)
  a <- suppressWarnings(suppressMessages(psych::alpha(items, warnings = FALSE)))
  list(alpha = a$total$raw_alpha, std_alpha = a$total$std.alpha, n = nrow(items), k_items = ncol(items))
}

analyse_design <- function(path) {
  d <- read.csv(path, stringsAsFactors = FALSE, na.strings = "")
  d$group[is.na(d$group)] <- ""
  conditions <- unique(d$condition)
  has_group <- length(setdiff(unique(d$group), "")) >= 2
  scores <- score_table(d)
  result <- list(conditions = conditions, scales = list())
  for (scale_name in unique(d$scale)) {
    s <- scores[scores$scale == scale_name, ]
    descriptives <- lapply(conditions, function(cond) {
      x <- s$score[s$condition == cond & !is.na(s$score)]
      list(n = length(x), mean = mean(x), sd = sd(x))
    })
    names(descriptives) <- conditions
    complete <- complete_cases(s, conditions, has_group)
    left_out <- sort(setdiff(unique(s$subject), as.character(unique(complete$subject))))
    entry <- list(descriptives = descriptives, n_complete = nlevels(complete$subject),
                  left_out = I(left_out))
    entry$rm_anova <- safely(afex_tables(complete, NULL, 3)$within)
    if (length(conditions) >= 3) entry$rm_spherical <- safely(spherical_test(complete))
    if (has_group) {
      entry$mixed_type3 <- safely(afex_tables(complete, "group", 3))
      entry$mixed_type2 <- safely(afex_tables(complete, "group", 2))
      entry$groups <- as.list(table(complete$group[!duplicated(complete$subject)]))
    }
    entry$pairwise <- pairwise_tests(complete, conditions)
    if (length(conditions) >= 3) {
      wide <- reshape(complete[, c("subject", "condition", "score")], idvar = "subject",
                      timevar = "condition", direction = "wide")
      f <- suppressWarnings(friedman.test(as.matrix(wide[, -1])))
      entry$friedman <- list(chi2 = unname(f$statistic), dof = unname(f$parameter), p = f$p.value)
    }
    pooled <- alpha_of(d, scale_name)
    if (!is.null(pooled)) {
      entry$alpha <- list(pooled = pooled)
      for (cond in conditions) entry$alpha[[cond]] <- alpha_of(d, scale_name, cond)
    }
    result$scales[[scale_name]] <- entry
  }
  result
}

designs <- sort(sub("\\.csv$", "", list.files(".", pattern = "\\.csv$")))
reference <- list(
  made_with = sprintf("%s; afex %s, car %s, psych %s", R.version.string, packageVersion("afex"),
                      packageVersion("car"), packageVersion("psych")),
  designs = setNames(lapply(paste0(designs, ".csv"), analyse_design), designs)
)
write_json(reference, "reference.json", auto_unbox = TRUE, digits = NA, na = "null", pretty = TRUE)
cat("wrote reference.json for", length(designs), "designs\n")
