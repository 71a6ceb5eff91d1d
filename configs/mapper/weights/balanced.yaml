# lambda_r / lambda_s / lambda_d / lambda_f: the paper's balanced preset (Table 6)
rgb: 0.4
sem: 0.3
depth: 0.2
feat: 0.1
