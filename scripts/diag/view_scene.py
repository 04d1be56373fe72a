# Development aid (numpy + matplotlib): a scene in its true mouth frame, coloured by depth along
# the true normal, with the true inner contour; and slices through it.
# usage: python3 scripts/diag/view_scene.py SCENE_DIR OUT.png
import sys, json, struct, numpy as np, matplotlib
matplotlib.use('Agg'); import matplotlib.pyplot as plt
def read_ply(p):
    b=open(p,'rb').read(); h=b.index(b'end_header\n')+11
    hdr=b[:h].decode(); n=int([l for l in hdr.split('\n') if l.startswith('element vertex')][0].split()[2])
    return np.frombuffer(b[h:h+12*n],dtype='<f4').reshape(n,3).astype(float)
d=sys.argv[1]; t=json.load(open(d+'/truth.json')); P=read_ply(d+'/cloud.ply')
n=np.array(t['normal']); c=np.array(t['centre_mm'])
x=np.array([1.0,0,0]); x-=n*x.dot(n); x/=np.linalg.norm(x); y=np.cross(n,x)
L=np.c_[(P-c)@x,(P-c)@y,(P-c)@n]
C=np.array(t['contour_mm']); Lc=np.c_[(C-c)@x,(C-c)@y,(C-c)@n]
fig,ax=plt.subplots(1,3,figsize=(18,6))
m=np.abs(L[:,2])<60
s=ax[0].scatter(L[m,0],L[m,1],c=L[m,2],s=3,cmap='jet',vmin=-15,vmax=8); plt.colorbar(s,ax=ax[0]); ax[0].plot(Lc[:,0],Lc[:,1],'k-',lw=0.8); ax[0].set_aspect('equal'); ax[0].invert_yaxis(); ax[0].set_title(d.split('/')[-1]+' w (mm, +towards cam)')
sel=np.abs(L[:,0])<3; ax[1].scatter(L[sel&m,1],L[sel&m,2],s=3); ax[1].scatter(Lc[np.abs(Lc[:,0])<3,1],Lc[np.abs(Lc[:,0])<3,2],c='r',s=20); ax[1].set_title('vertical slice |u|<3: v vs w'); ax[1].set_aspect('equal')
sel=np.abs(L[:,1])<2; ax[2].scatter(L[sel&m,0],L[sel&m,2],s=3); ax[2].set_title('horizontal slice |v|<2: u vs w'); ax[2].set_aspect('equal')
plt.tight_layout(); plt.savefig(sys.argv[2],dpi=70)
