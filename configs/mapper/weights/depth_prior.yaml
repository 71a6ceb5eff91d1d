# lambda_r / lambda_s / lambda_d / lambda_f of the Sem-SLAM loss: the paper's choice (its Table 6, depth-prioritised)
rgb: 0.3
sem: 0.2
depth: 0.4
feat: 0.1
