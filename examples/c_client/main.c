/* Call an exported model's compiled step and mode probability from C.
 *
 *   ./c_client [mean_x mean_y  cov_11 cov_21 cov_12 cov_22  action_x action_y]
 *
 * (a 2-D state and action as in models/paper_full; matrices are column-major). Prints one
 * line per output, "<function> <output>: v1 v2 ..." with every nonzero in column-major
 * order and 17 significant digits.
 *
 * How CasADi's generated functions are called (docs/export.md, "Calling the C code"):
 *  - f(arg, res, iw, w, mem): arg[i] points at input i's nonzeros, res[j] at output j's.
 *    arg, res, iw and w must be at least as long as f_work() says (sz_arg >= n_in: the
 *    extra slots are scratch space); mem comes from f_checkout() and goes back to
 *    f_release(); f_incref()/f_decref() bracket the use of the function.
 *  - sparsity arrays: {nrow, ncol, 1} for a dense matrix; otherwise the compressed column
 *    form {nrow, ncol, colind[0..ncol], row[0..nnz-1]}.
 *  - jac_f takes f's inputs followed by one placeholder per output of f ("out_<name>",
 *    with zero nonzeros: pass NULL) and returns the blocks jac_<out>_<in> for every output
 *    and input, each a dense (numel(out), numel(in)) matrix, column-major.
 */
#include <stdio.h>
#include <stdlib.h>

#include "client_config.h"
#include "moderl_model.h"

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

typedef struct {
  const char* name;
  int (*eval)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
  int (*work)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
  casadi_int (*n_in)(void);
  casadi_int (*n_out)(void);
  const casadi_int* (*sparsity_in)(casadi_int);
  const casadi_int* (*sparsity_out)(casadi_int);
  const char* (*name_out)(casadi_int);
  int (*checkout)(void);
  void (*release)(int);
  void (*incref)(void);
  void (*decref)(void);
} Fn;

#define FN(f)                                                                         \
  {#f, f, f##_work, f##_n_in, f##_n_out, f##_sparsity_in, f##_sparsity_out, f##_name_out, \
   f##_checkout, f##_release, f##_incref, f##_decref}
#define FN_X(f) FN_Y(f)
#define FN_Y(f) FN(f)

static casadi_int nnz(const casadi_int* sp) {
  casadi_int nrow = sp[0], ncol = sp[1];
  if (sp[2] == 1) return nrow * ncol; /* dense: {nrow, ncol, 1} */
  return sp[2 + ncol];                /* compressed column: colind[ncol] */
}

/* Evaluate fn on the given inputs (NULL for zero-nonzero placeholders); print outputs. */
static int call(const Fn* fn, const casadi_real** inputs) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, j;
  fn->incref();
  if (fn->work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  const casadi_real** arg = calloc(sz_arg, sizeof *arg);
  casadi_real** res = calloc(sz_res, sizeof *res);
  casadi_int* iw = calloc(sz_iw > 0 ? sz_iw : 1, sizeof *iw);
  casadi_real* w = calloc(sz_w > 0 ? sz_w : 1, sizeof *w);
  casadi_int n_out = fn->n_out();
  for (i = 0; i < fn->n_in(); ++i) arg[i] = nnz(fn->sparsity_in(i)) ? inputs[i] : NULL;
  for (j = 0; j < n_out; ++j) res[j] = calloc(nnz(fn->sparsity_out(j)) + 1, sizeof **res);
  int mem = fn->checkout();
  int status = fn->eval(arg, res, iw, w, mem);
  fn->release(mem);
  for (j = 0; j < n_out && status == 0; ++j) {
    printf("%s %s:", fn->name, fn->name_out(j));
    for (i = 0; i < nnz(fn->sparsity_out(j)); ++i) printf(" %.17g", res[j][i]);
    printf("\n");
  }
  for (j = 0; j < n_out; ++j) free(res[j]);
  free(arg), free(res), free(iw), free(w);
  fn->decref();
  return status;
}

int main(int argc, char** argv) {
  /* default: the paper's start state, a small covariance, a move up and left */
  double x[8] = {2.0, -2.5, 0.01, 0.002, 0.002, 0.02, -0.5, 1.0};
  if (argc != 1 && argc != 9) {
    fprintf(stderr, "usage: %s [mx my c11 c21 c12 c22 ax ay]\n", argv[0]);
    return 2;
  }
  for (int i = 1; i < argc; ++i) x[i - 1] = strtod(argv[i], NULL);
  const double *mean = x, *cov = x + 2, *action = x + 6;
  const Fn step = FN_X(STEP_FN), jac_step = FN_X(CAT(jac_, STEP_FN));
  const Fn prob = FN(mode_probability_paper), jac_prob = FN(jac_mode_probability_paper);
  const Fn prob_int = FN(mode_probability_integrated);
  const Fn jac_prob_int = FN(jac_mode_probability_integrated);
  const casadi_real* step_in[5] = {mean, cov, action, NULL, NULL};
  const casadi_real* prob_in[3] = {mean, cov, NULL};
  int status = call(&step, step_in) || call(&jac_step, step_in) || call(&prob, prob_in) ||
               call(&jac_prob, prob_in) || call(&prob_int, prob_in) ||
               call(&jac_prob_int, prob_in);
  if (status) fprintf(stderr, "a CasADi function returned an error\n");
  return status;
}
