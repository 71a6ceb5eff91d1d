# lambda_r / lambda_s / lambda_d / lambda_f: the paper's semantics-prioritised preset (Table 6)
rgb: 0.3
sem: 0.4
depth: 0.2
feat: 0.1
