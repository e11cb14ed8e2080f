# Global average pooling of the last feature map (the paper's choice).
kind: avg
